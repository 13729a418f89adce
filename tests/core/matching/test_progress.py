"""match()'s progress hook: the stages in order with fractions in [0, 1], only in the calling process, and a
raising hook ends the match."""

import os

import numpy as np
import pytest
from messy_shapes import character, posed
from shapes import K

import fmaps_core as fc
from fmaps_core import OptionError
from fmaps_core.matching.progress import STAGES

OPTS = dict(k=K, k_init=20)


class Stop(Exception):
    pass


def _calls(*args, **kwargs):
    seen = []
    m = fc.match(*args, progress=lambda stage, fraction: seen.append((stage, fraction, os.getpid())), **kwargs)
    return m, seen


def _in_order(seen):
    stages = [s for s, _, _ in seen]
    fractions = [f for _, f, _ in seen]
    assert all(0.0 <= f <= 1.0 for f in fractions)
    assert fractions == sorted(fractions)
    order = [STAGES.index(s) for s in stages]
    assert order == sorted(order)
    return stages


@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")  # forced, see test_parallel
def test_direct_stages_in_order_in_this_process_only(bilateral_pair, monkeypatch, tmp_path):
    from fmaps_core import parallel

    monkeypatch.setattr(parallel, "_can_fork", lambda: True)  # the bases and the scoring really forked
    log = tmp_path / "calls.txt"  # a forked worker's calls would land here too, unlike in a list

    def hook(stage, fraction):
        with open(log, "a") as f:
            f.write(f"{stage} {fraction!r} {os.getpid()}\n")

    m = fc.match(bilateral_pair.source, bilateral_pair.target, **OPTS, n_jobs=2, progress=hook)
    seen = [(s, float(f), int(p)) for s, f, p in (line.split() for line in log.read_text().splitlines())]
    assert _in_order(seen) == ["sides", "candidates", "selection", "refinement", "quality"]
    assert {pid for _, _, pid in seen} == {os.getpid()}
    plain = fc.match(bilateral_pair.source, bilateral_pair.target, **OPTS, n_jobs=2)
    np.testing.assert_array_equal(m.target_to_source, plain.target_to_source)  # the hook changes nothing


def test_parts_and_proxy_routes_report_their_own_stages(bilateral_pair):
    source, _ = character(nails=0)  # a body with two eyes
    target, _ = posed(source)
    _, seen = _calls(source, target, **OPTS)
    assert _in_order(seen) == ["sides", "candidates", "selection", "refinement", "parts", "quality"]
    _, seen = _calls(bilateral_pair.source, bilateral_pair.target, **OPTS, proxy_vertices=300, proxy_above=400)
    assert _in_order(seen) == ["proxy", "sides", "candidates", "selection", "refinement", "lift", "quality"]


WORK = {"sides": ("pipeline", "side_stage"), "candidates": ("pipeline", "candidate_starts"),
        "selection": ("pipeline", "scored_candidates"), "refinement": ("pipeline", "refined"),
        "quality": ("api", "attach_quality")}


@pytest.mark.parametrize("stop_at", list(WORK))
def test_a_raising_hook_stops_the_match(bilateral_pair, monkeypatch, stop_at):
    """The hook raises on entering a stage: the exception comes out and that stage's work never starts."""
    import importlib

    ran = []
    for stage, (module, name) in WORK.items():
        mod = importlib.import_module(f"fmaps_core.matching.{module}")
        real = getattr(mod, name)
        monkeypatch.setattr(mod, name, lambda *a, _real=real, _stage=stage, **kw: ran.append(_stage) or _real(*a, **kw))

    def hook(stage, fraction):
        if stage == stop_at:
            raise Stop(stage)

    with pytest.raises(Stop, match=stop_at):
        fc.match(bilateral_pair.source, bilateral_pair.target, **OPTS, n_verify=1, progress=hook)
    assert ran == list(WORK)[:list(WORK).index(stop_at)]


def test_progress_must_be_callable(bilateral_pair):
    with pytest.raises(OptionError, match="progress must be a callable"):
        fc.match(bilateral_pair.source, bilateral_pair.target, **OPTS, progress="yes")
