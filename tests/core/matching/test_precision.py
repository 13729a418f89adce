"""The precision stage of match(): larger bases, a finer map on a shape with a known map, its option."""

import numpy as np
import pytest
from shapes import K

import fmaps_core as fc
from fmaps_core import Match, OptionError, match
from fmaps_core.matching.options import declared

OPTS = dict(k=K, k_init=20)


@pytest.fixture(scope="module")
def plain(bent_pair):
    return match(bent_pair.source, bent_pair.target, **OPTS)


@pytest.fixture(scope="module")
def precise(bent_pair):
    return match(bent_pair.source, bent_pair.target, **OPTS, k_precise=60)


def test_precision_stage_gives_a_larger_map_no_worse_than_the_plain_one(bent_pair, plain, precise):
    assert precise.C.shape == (60, 60) and precise.source_basis.k == 60 and precise.target_basis.k == 60
    assert precise.info["k_precise"] == 60 and plain.info["k_precise"] is None
    assert "precise" in precise.timings and "precise" not in plain.timings
    assert precise.target_to_source.shape == (bent_pair.target.n_vertices,)
    after, before = bent_pair.error(precise.target_to_source), bent_pair.error(plain.target_to_source)
    assert after < 0.035 and after <= 1.05 * before
    assert np.isfinite(precise.C).all() and precise.info["quality"]["verdict"] == plain.info["quality"]["verdict"]


def test_precise_match_round_trip_rebuilds_its_bases(tmp_path, bent_pair, precise):
    precise.save(tmp_path / "m.npz")
    back = Match.load(tmp_path / "m.npz")
    bs, bt = back.rebuild_bases(bent_pair.source, bent_pair.target)
    assert bs.k == 60 and bt.k == 60
    # The stored C is the projection of the point map in the bases it was made in: the rebuilt ones.
    assert np.allclose(fc.fmap_from_pointwise(precise.target_to_source, bs, bt, 60, 60), back.C, atol=1e-6)


@pytest.mark.parametrize("kwargs, message", [
    (dict(k_precise=K), f"k_precise={K} is not allowed with k={K}: k_precise must be above k"),
    (dict(k_precise=2), "k_precise=2 is not allowed: k_precise must be a whole number of at least 3"),
    (dict(k_precise=5000), "k_precise=5000 but mesh"),
])
def test_bad_k_precise_raises_one_option_error(bent_pair, kwargs, message):
    with pytest.raises(OptionError, match=message):
        match(bent_pair.source, bent_pair.target, **OPTS, **kwargs)


def test_k_precise_is_declared_off_by_default():
    spec = declared("k_precise")
    assert spec.default is None and "no precision stage" in spec.none
    assert match.__kwdefaults__["k_precise"] is None


def test_a_part_with_fewer_vertices_than_k_precise_keeps_what_it_has():
    """A second part of 240 vertices matched spectrally beside a body: k_precise above its size is no error."""
    from shapes import bend_z, creature, tube

    body = creature(symmetric=False, subdivisions=4)
    tv, tf = tube(n_around=12, n_along=20, radius=0.5, length=2.5)

    def with_tube(vertices, shift, name):
        return fc.Mesh(np.vstack([vertices, tv + shift]), np.vstack([body.faces, tf + len(vertices)]), name=name)

    src = with_tube(body.vertices, [3.0, 0.0, 0.0], "source")
    tgt = with_tube(bend_z(body.vertices, 3.0), [3.0, 0.1, 0.0], "target")
    m = match(src, tgt, k=40, k_precise=len(tv) + 10)
    assert [p["treatment"].split(" ")[0] for p in m.info["parts"]] == ["spectral", "spectral"]  # the tube too
    assert m.C.shape == (len(tv) + 10,) * 2
    n_body = body.n_vertices
    tube_images = m.target_to_source[n_body:]
    assert (tube_images >= n_body).all()  # the tube's vertices land on the source's tube
    # The body's vertex i is the same point on both sides: its precise map stays close to the truth.
    body_images = m.target_to_source[:n_body]
    miss = np.linalg.norm(body.vertices[body_images] - body.vertices, axis=1) / np.sqrt(body.area)
    assert miss.mean() < 0.08  # a right map (0.04 here); a turned or mirrored body is off by 0.3 or more
