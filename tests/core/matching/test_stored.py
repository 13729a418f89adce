"""The one stored form of a Match: dict (arrays or JSON-able) and npz, format version 2; version 1 files
still load; every malformed input gives one MapError naming the file or dict and what is wrong."""

import json

import numpy as np
import pytest

import fmaps_core as fc
from fmaps_core.matching import stored


def _match():
    rng = np.random.default_rng(0)
    info = {"source_vertices": 7, "target_vertices": 5, "k": 4, "proxy_above": 50000, "chosen": "identity",
            "proxy": {"source_vertices": 3, "target_vertices": None, "proxy_vertices": 2000, "proxy_above": 6,
                      "shared": False}}
    return fc.Match(rng.normal(size=(4, 3)), [6, 0, 2, 2, 1], info=info, timings={"total": 1.5})


def _same(a, b):
    np.testing.assert_array_equal(a.C, b.C)
    np.testing.assert_array_equal(a.target_to_source, b.target_to_source)
    assert a.info == b.info and a.timings == b.timings and a.basis_options() == b.basis_options()


def test_dict_round_trips_with_arrays_and_as_json():
    m = _match()
    d = m.to_dict()
    assert d["format"] == "fmaps match" and d["format_version"] == stored.FORMAT_VERSION == 2
    assert isinstance(d["C"], np.ndarray) and d["target_to_source"].dtype == np.int64
    assert d["basis_options"] == {"k": 4, "denoise": 0, "layer": None, "proxy_vertices": 2000, "proxy_above": 6,
                                  "proxy_shared": False}
    _same(fc.Match.from_dict(d), m)
    text = json.dumps(m.to_dict(arrays=False))
    _same(fc.Match.from_dict(json.loads(text)), m)
    # The point map may live elsewhere (the add-on keeps it in a mesh attribute).
    d = m.to_dict(arrays=False, point_map=False)
    assert "target_to_source" not in d
    _same(fc.Match.from_dict(d, target_to_source=m.target_to_source), m)
    with pytest.raises(fc.MapError, match="no target_to_source"):
        fc.Match.from_dict(d)


def test_npz_round_trip_and_recorded_basis_options_rebuild_the_bases(tmp_path, monkeypatch):
    m = fc.Match(np.eye(3), [0, 1, 2], info={"proxy_above": 50000},
                 basis_options={"k": 3, "proxy_vertices": 500, "proxy_above": 100, "proxy_shared": True})
    m.save(tmp_path / "m")  # numpy adds .npz; load finds it
    back = fc.Match.load(tmp_path / "m")
    _same(back, m)
    seen = []
    monkeypatch.setattr("fmaps_core.matching.result.match_bases", lambda *a, **kw: seen.append(kw) or (None, None))
    back.rebuild_bases("source", "target", cache_dir="here")
    # A record without "denoise" or "layer" is from before the meshes were denoised or layered for the operators:
    # rebuilt without.
    assert seen == [{"denoise": 0, "layer": None, "k": 3, "proxy_vertices": 500, "proxy_above": 100, "proxy_shared": True,
                     "cache_dir": "here"}]
    layer = {"mesh": "target", "thickness": 0.0125}
    fresh = fc.Match(np.eye(3), [0, 1, 2], info={"denoise": 10, "k": 3, "layer": layer})
    again = fc.Match.from_dict(json.loads(json.dumps(fresh.to_dict(arrays=False))))
    assert again.basis_options()["denoise"] == 10 and again.basis_options()["layer"] == layer


def test_version_1_files_still_load(tmp_path):
    """An npz as Match.save wrote it before the format had a name and basis options."""
    m = _match()
    path = tmp_path / "v1.npz"
    np.savez_compressed(path, C=m.C, target_to_source=m.target_to_source, info=np.array(json.dumps(m.info)),
                        timings=np.array(json.dumps(m.timings)), format_version=1, source_evals=np.arange(3.0))
    back = fc.Match.load(path)
    _same(back, m)  # basis options implied by info, as before
    assert back.basis_options()["proxy_vertices"] == 2000 and back.basis_options()["denoise"] == 0
    # ... and one from before the proxy size was recorded: 12,000-vertex proxies.
    info = dict(m.info, proxy={k: v for k, v in m.info["proxy"].items() if k != "proxy_vertices"})
    np.savez_compressed(path, C=m.C, target_to_source=m.target_to_source, info=np.array(json.dumps(info)),
                        format_version=1)
    assert fc.Match.load(path).basis_options()["proxy_vertices"] == 12000


def _saved(tmp_path, **arrays):
    path = tmp_path / "bad.npz"
    m = _match()
    base = dict(C=m.C, target_to_source=m.target_to_source, info=np.array(json.dumps(m.info)), format_version=2)
    np.savez(path, **{k: v for k, v in {**base, **arrays}.items() if v is not None})
    return path


@pytest.mark.parametrize("arrays, message", [
    ({"C": np.array("0.5 0.1")}, "C must be a non-empty 2-D array of numbers.*got a string"),
    ({"C": np.ones(3)}, "C must be a non-empty 2-D array"),
    ({"C": np.array([[1.0, np.nan]])}, "C has NaN or infinite entries"),
    ({"target_to_source": np.array([0.0, 1.0])}, "target_to_source must be .*whole numbers"),
    ({"target_to_source": np.array([[0, 1]])}, "target_to_source must be a non-empty 1-D"),
    ({"target_to_source": np.array([0, -1])}, "outside 0..6"),
    ({"target_to_source": np.array([0, 7])}, "outside 0..6"),
    ({"info": np.array("[1, 2]")}, "info must be a dict.*got a list"),
    ({"info": np.array("{oops")}, "info is not valid JSON"),
    ({"info": np.arange(3)}, "info must be a JSON string"),
    ({"format_version": 3}, "format version 3.*update fmaps_core"),
    ({"format_version": None}, "not a fmaps match"),
])
def test_malformed_npz_files_give_one_clear_error(tmp_path, arrays, message):
    path = _saved(tmp_path, **arrays)
    with pytest.raises(fc.MapError, match=message) as caught:
        fc.Match.load(path)
    assert str(caught.value).startswith(str(path)) and "\n" not in str(caught.value)


def test_files_that_are_not_matches(tmp_path):
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    with pytest.raises(fc.MapError, match=f"{empty}: the file is empty"):
        fc.Match.load(empty)
    other = tmp_path / "other.npz"
    np.savez(other, vertices=np.zeros((3, 3)))
    with pytest.raises(fc.MapError, match=f"{other}: not a fmaps match .*it has vertices"):
        fc.Match.load(other)
    text = tmp_path / "text.npz"
    text.write_text("C = [[1]]")
    with pytest.raises(fc.MapError, match=f"{text}: not a fmaps match file .not an npz archive"):
        fc.Match.load(text)
    npy = tmp_path / "plain.npy"
    np.save(npy, np.eye(3))
    with pytest.raises(fc.MapError, match="not an npz archive"):
        fc.Match.load(npy)
    with pytest.raises(fc.MapError, match="cannot read the match file"):
        fc.Match.load(tmp_path / "missing.npz")
    with pytest.raises(fc.MapError, match="not a fmaps match"):
        fc.Match.load(str(_saved(tmp_path, C=None)))


@pytest.mark.parametrize("change, message", [
    ({"C": "[[1, 0], [0, 1]]"}, "x: C must be .*got a string"),
    ({"C": [[1.0, 0.0], [0.0]]}, "x: C is not an array"),
    ({"info": [1, 2]}, "x: info must be a dict"),
    ({"timings": "fast"}, "x: timings must be a dict"),
    ({"target_to_source": [0, 1.5]}, "x: target_to_source must be"),
    ({"format": "something else"}, "x: format is 'something else'"),
    ({"format_version": "2"}, "x: format version '2'"),
    ({"basis_options": {"k": 3, "proxy_size": 10}}, "x: basis_options has unknown keys proxy_size"),
    ({"basis_options": {"k": 0}}, "x: basis_options must hold"),
    ({"basis_options": {"k": 3, "layer": {"mesh": "both", "thickness": 0.01}}}, "x: basis_options must hold"),
    ({"basis_options": {"k": 3, "layer": {"mesh": "source", "thickness": 0.0}}}, "x: basis_options must hold"),
])
def test_malformed_dicts_give_one_clear_error(change, message):
    d = {**_match().to_dict(arrays=False), **change}
    with pytest.raises(fc.MapError, match=message):
        fc.Match.from_dict(d, where="x")
    with pytest.raises(fc.MapError, match="stored match: a stored match is a dict, got a list"):
        fc.Match.from_dict([1, 2])
