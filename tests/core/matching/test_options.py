"""match()'s options: declared once, checked once, one clear line for a bad value."""

import dataclasses

import numpy as np
import pytest
from shapes import icosphere

import fmaps_core as fc
from fmaps_core import MatchOptions, OptionError
from fmaps_core.matching.options import BasisOptions, CandidateOptions, ProxyOptions, declared


@pytest.fixture(scope="module")
def small():
    return icosphere(1)  # 42 vertices


@pytest.mark.parametrize("kwargs, words", [
    (dict(k=30.0), "k=30.0 is not allowed: k must be a whole number of at least 2"),
    (dict(k="100"), "k='100' is not allowed"),
    (dict(k=None), "k=None is not allowed"),
    (dict(k=True), "k=True is not allowed"),
    (dict(k_init=[]), "k_init=[] is not allowed: k_init must be a whole number of at least 2 or a non-empty list"),
    (dict(k_init=[20, 2.5]), "k_init=[20, 2.5]"),
    (dict(n_jobs=None), "n_jobs=None is not allowed: n_jobs must be a whole number of at least 1"),
    (dict(n_jobs=0), "n_jobs=0 is not allowed"),
    (dict(n_jobs=-1), "n_jobs=-1 is not allowed"),
    (dict(n_samples=0), "n_samples=0 is not allowed: n_samples must be a whole number of at least 1 (or None: all)"),
    (dict(refine="newton"), "refine must be one of 'zoomout', 'icp', 'none'"),
    (dict(laplacian_weights="intrinsic"), "laplacian_weights must be one of 'auto', 'cotangent', 'uniform', 'robust'"),
    (dict(w_lap=-1.0), "w_lap=-1.0 is not allowed: w_lap must be a number of at least 0"),
    (dict(w_lap=float("nan")), "w_lap=nan"),
    (dict(rigid_radius=0), "rigid_radius must be a number above 0"),
    (dict(extrinsic="yes"), "extrinsic must be True or False"),
    (dict(cache_dir=3), "cache_dir must be a folder path (or None: no cache)"),
    (dict(proxy_above=-1), "proxy_above must be a whole number of at least 0 (or None: never)"),
    (dict(k=20, k_init=30), "need 2 <= k_init <= k"),
])
def test_a_bad_option_is_one_clear_line(small, kwargs, words):
    with pytest.raises(OptionError) as err:
        fc.match(small, small, **kwargs)
    message = str(err.value)
    assert words in message and "\n" not in message


def test_k_above_the_vertex_count_is_refused(small):
    with pytest.raises(OptionError, match=r"k=100 but mesh icosphere\w* has only 42 vertices"):
        fc.match(small, small)
    with pytest.raises(OptionError, match="only 42 vertices"):
        fc.match(small, small, k=43, method="paper2012")


def test_k_init_is_only_checked_against_k_where_it_is_used():
    assert MatchOptions.from_keywords(k=10, method="paper2012").basis.k == 10
    with pytest.raises(OptionError, match="k_init"):
        MatchOptions.from_keywords(k=10)


def test_numpy_values_and_lists_are_accepted():
    o = MatchOptions.from_keywords(k=np.int64(60), k_init=np.array([30, 10, 30]), w_lap=np.float32(0.5),
                                   proxy_shared=np.bool_(False), n_samples=None, proxy_above=None)
    assert o.basis.k == 60 and o.candidates.k_init == (10, 30) and o.refine.n_samples is None


def test_defaults_are_match_s_defaults():
    """match()'s keyword defaults are the option objects' defaults: one declaration."""
    keywords = MatchOptions().keywords()
    defaults = fc.match.__kwdefaults__
    assert {k: defaults[k] for k in keywords} == dict(keywords, k_init=20)
    assert declared("k").default == BasisOptions.k == 100
    assert declared("orientation").choices.keys() == {"preserving", "reversing", "any"}
    assert fc.matching.proxy.DEFAULT_VERTICES == ProxyOptions.proxy_vertices


def test_option_objects_are_frozen_and_checked_when_made():
    o = MatchOptions()
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.basis.k = 3
    with pytest.raises(OptionError, match="sign_modes=-1"):
        CandidateOptions(sign_modes=-1)
    with pytest.raises(OptionError, match="basis must be a BasisOptions"):
        MatchOptions(basis={"k": 50})
    with pytest.raises(OptionError, match="unknown option 'kk'"):
        MatchOptions.from_keywords(kk=3)
    assert o.with_keywords(refine="icp").refine.refine == "icp" and o.refine.refine == "zoomout"


def test_options_object_gives_the_keyword_result(bilateral_pair, bilateral_bases):
    bs, bt = bilateral_bases
    kw = dict(k=30, k_init=10, sign_candidates=2, rigid_starts=0, n_verify=1)
    by_keywords = fc.match(bilateral_pair.source, bilateral_pair.target, source_basis=bs, target_basis=bt, **kw)
    by_object = fc.match(bilateral_pair.source, bilateral_pair.target, source_basis=bs, target_basis=bt,
                         options=MatchOptions.from_keywords(**kw))
    np.testing.assert_array_equal(by_object.C, by_keywords.C)
    np.testing.assert_array_equal(by_object.target_to_source, by_keywords.target_to_source)
    with pytest.raises(OptionError, match=r"k=30 and options= given together: set it in options instead"):
        fc.match(bilateral_pair.source, bilateral_pair.target, k=30, options=MatchOptions())
    with pytest.raises(OptionError, match="options must be a MatchOptions"):
        fc.match(bilateral_pair.source, bilateral_pair.target, options={"k": 30})
