"""The solve off the UI thread: invoke() and modal() driven headless with stand-ins for
the window (fake_ui.py); a completed background solve equals the synchronous one, a cancelled one writes
nothing. Also the map record the operators write, against api.compute_map's."""

import json
import sys
import threading
from pathlib import Path

import bpy
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "sample_scenes"))
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bpy_helpers import SKIN_GROUPS, group_weights, new_object, paint, paint_skin, select, snapshot  # noqa: E402
from fake_ui import FakeOperator, event, fake_context, run_modal  # noqa: E402
from make_pair import make_pair  # noqa: E402

import fmaps_addon  # noqa: E402
import fmaps_core as fc  # noqa: E402
from fmaps_addon import api, operators, store  # noqa: E402

K = 30
NAMES = SKIN_GROUPS


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    import os

    os.environ[api.BASES_CACHE_ENV] = str(tmp_path_factory.mktemp("bases"))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    fmaps_addon.register()
    source, target, truth = make_pair(700, 800, bend=0.2)  # a right map at k=30, judged good
    src = new_object("Source", source)
    paint_skin(src, source.vertices)
    made = []

    def target_object(name):
        obj = new_object(name, target)
        made.append(obj)
        return obj

    yield {"src": src, "target": target_object, "truth": truth}
    fmaps_addon.unregister()
    del os.environ[api.BASES_CACHE_ENV]


def _untouched(obj):
    return (len(obj.vertex_groups) == 0 and api.MAP_KEY not in obj
            and api.POINT_MAP_ATTRIBUTE not in obj.data.attributes)


@pytest.fixture
def interactive(monkeypatch):
    monkeypatch.setattr(operators, "_interactive", lambda: True)


def test_completed_background_solve_equals_the_synchronous_one(pair, interactive):
    src = pair["src"]
    sync_tgt, bg_tgt = pair["target"]("SyncTarget"), pair["target"]("BackgroundTarget")
    select(src, sync_tgt)
    assert bpy.ops.object.fmaps_transfer_vertex_groups(k=K) == {"FINISHED"}

    ctx = fake_context(src, bg_tgt)
    op = FakeOperator(operators.FMAPS_OT_transfer_vertex_groups, k=K)
    assert op.invoke(ctx, event("NONE")) == {"RUNNING_MODAL"}
    wm = ctx.window_manager
    assert wm.handlers == [op] and len(wm.timers) == 1 and op._thread is None  # reading starts on the first tick
    assert run_modal(op, ctx) == {"FINISHED"}
    assert not wm.timers and wm.progress[0] == ("begin", 0, 1) and wm.progress[-1] == ("end",)
    assert ("update", 1) in wm.progress
    # One stage per timer tick, so the status bar shows each: reading, solving the target, writing; then cleared.
    status = ctx.workspace.status
    assert status[0] == "fmaps: reading 1 target" and status[-2] == "fmaps: writing BackgroundTarget"
    assert status[-1] is None
    assert any(s.startswith("fmaps: matching") and "target BackgroundTarget 1 of 1  (Esc to cancel)" in s
               for s in status[1:-2]), status
    assert op._thread is not threading.current_thread() and not op._thread.is_alive()
    (info,) = op.texts("INFO")
    assert "BackgroundTarget: 3 groups (new map)" in info, info

    # The same map and the same weights as the synchronous execute().
    rec_sync, rec_bg = json.loads(sync_tgt[api.MAP_KEY]), json.loads(bg_tgt[api.MAP_KEY])
    np.testing.assert_allclose(rec_bg["C"], rec_sync["C"], atol=1e-9)
    np.testing.assert_array_equal(store.read_match(bg_tgt).target_to_source, store.read_match(sync_tgt).target_to_source)
    assert [g.name for g in bg_tgt.vertex_groups] == [g.name for g in sync_tgt.vertex_groups] == NAMES
    for name in NAMES:
        np.testing.assert_allclose(group_weights(bg_tgt, name), group_weights(sync_tgt, name), atol=1e-6)
    # The operator took the panel's values for what it was not given.
    assert op.max_influences == bpy.context.scene.fmaps.max_influences and op.k == K


def _blocked_match(monkeypatch):
    """fc.match waits for the returned event: the worker is mid-solve until the test releases it."""
    release, entered = threading.Event(), threading.Event()
    real = fc.match

    def match(*args, **kwargs):
        entered.set()
        assert release.wait(120)
        return real(*args, **kwargs)

    monkeypatch.setattr(fc, "match", match)
    return release, entered


def test_cancelled_background_solve_writes_nothing(pair, interactive, monkeypatch):
    src, tgt = pair["src"], pair["target"]("CancelTarget")
    release, entered = _blocked_match(monkeypatch)
    ctx = fake_context(src, tgt)
    op = FakeOperator(operators.FMAPS_OT_transfer_vertex_groups, k=K)
    assert op.invoke(ctx, event("NONE")) == {"RUNNING_MODAL"}
    assert op.modal(ctx, event("TIMER")) == {"PASS_THROUGH"}  # read, the worker started
    assert entered.wait(60)
    assert op.modal(ctx, event("TIMER")) == {"PASS_THROUGH"}  # still solving: the UI gets its events
    assert op.modal(ctx, event("MOUSEMOVE")) == {"PASS_THROUGH"}
    assert op.modal(ctx, event("ESC", "PRESS")) == {"CANCELLED"}
    assert ctx.workspace.status[-1] is None and not ctx.window_manager.timers
    assert ctx.window_manager.progress[-1] == ("end",)
    assert any("cancelled; nothing was written" in t for t in op.texts("WARNING"))
    release.set()
    op._thread.join(120)
    assert op._outcome == {"cancelled": True}  # the worker stopped at its next stage, its result dropped
    assert _untouched(tgt)


CORE_WORK = {"sides": ("pipeline", "side_stage"), "candidates": ("pipeline", "candidate_starts"),
             "selection": ("pipeline", "scored_candidates"), "refinement": ("pipeline", "refined"),
             "quality": ("api", "attach_quality")}


def test_esc_stops_the_core_match_within_one_stage(pair, interactive, monkeypatch):
    """Esc while fmaps_core.match is in its first stage: the match stops at the next stage boundary (the later
    stages never start) and every object is as it was."""
    import importlib

    src, tgt = pair["src"], pair["target"]("MidMatchTarget")
    paint(tgt, "side.L", np.full(len(tgt.data.vertices), 0.3)).lock_weight = True
    tgt["note"] = "the artist's"
    ran = []
    for stage, (module, name) in CORE_WORK.items():
        mod = importlib.import_module(f"fmaps_core.matching.{module}")
        real = getattr(mod, name)
        monkeypatch.setattr(mod, name, lambda *a, _real=real, _stage=stage, **kw: ran.append(_stage) or _real(*a, **kw))
    before = {o.name: snapshot(o) for o in (src, tgt)}
    objects = sorted(o.name for o in bpy.data.objects)

    in_core, escaped = threading.Event(), threading.Event()

    def on_change(progress):  # the worker, entering a stage: held in the core's first one until Esc
        if "bases and descriptors" in progress.text():
            in_core.set()
            assert escaped.wait(120)

    ctx = fake_context(src, tgt)
    op = FakeOperator(operators.FMAPS_OT_transfer_vertex_groups, k=K)
    assert op.invoke(ctx, event("NONE")) == {"RUNNING_MODAL"}
    op._progress._on_change = on_change
    assert op.modal(ctx, event("TIMER")) == {"PASS_THROUGH"}  # read, the worker started
    assert in_core.wait(60)
    assert op.modal(ctx, event("TIMER")) == {"PASS_THROUGH"}
    assert any(s.startswith("fmaps: matching: bases and descriptors") for s in ctx.workspace.status), ctx.workspace.status
    assert op.modal(ctx, event("ESC", "PRESS")) == {"CANCELLED"}
    escaped.set()
    op._thread.join(120)
    assert not op._thread.is_alive() and op._outcome == {"cancelled": True}
    assert ran == ["sides"]  # the stage under way finished; no later stage of the match started
    assert {o.name: snapshot(o) for o in (src, tgt)} == before
    assert sorted(o.name for o in bpy.data.objects) == objects


def test_geometry_changed_during_the_solve_writes_nothing(pair, interactive, monkeypatch):
    src, tgt = pair["src"], pair["target"]("EditedTarget")
    release, entered = _blocked_match(monkeypatch)
    ctx = fake_context(src, tgt)
    op = FakeOperator(operators.FMAPS_OT_compute_map, k=K)
    assert op.invoke(ctx, event("NONE")) == {"RUNNING_MODAL"}
    assert op.modal(ctx, event("TIMER")) == {"PASS_THROUGH"}
    assert entered.wait(60)
    tgt.data.vertices[0].co.z += 0.1  # the artist keeps working while the solve runs
    release.set()
    assert run_modal(op, ctx) == {"CANCELLED"}
    assert any("EditedTarget: its mesh changed during the solve; nothing was written" in t for t in op.texts("ERROR"))
    assert _untouched(tgt)


def test_target_deleted_during_the_solve_writes_nothing(pair, interactive, monkeypatch):
    src, tgt = pair["src"], pair["target"]("DeletedTarget")
    other = pair["target"]("KeptTarget")
    release, entered = _blocked_match(monkeypatch)
    ctx = fake_context(src, other, tgt)
    op = FakeOperator(operators.FMAPS_OT_compute_map, k=K)
    assert op.invoke(ctx, event("NONE")) == {"RUNNING_MODAL"}
    assert op.modal(ctx, event("TIMER")) == {"PASS_THROUGH"}
    assert entered.wait(60)
    bpy.data.objects.remove(tgt)
    release.set()
    assert run_modal(op, ctx) == {"CANCELLED"}
    assert op.texts("ERROR") == ["DeletedTarget was deleted or renamed during the solve; nothing was written."]
    assert _untouched(other)


def test_error_in_the_worker_is_reported_and_writes_nothing(pair, interactive, monkeypatch):
    src, tgt = pair["src"], pair["target"]("FailTarget")

    def fail(*args, **kwargs):
        raise fc.BasisError("FailTarget: the eigensolver did not converge")

    monkeypatch.setattr(fc, "match", fail)
    ctx = fake_context(src, tgt)
    op = FakeOperator(operators.FMAPS_OT_transfer_vertex_groups, k=K)
    assert op.invoke(ctx, event("NONE")) == {"RUNNING_MODAL"}
    assert run_modal(op, ctx) == {"CANCELLED"}
    assert op.texts("ERROR") == ["FailTarget: the eigensolver did not converge"]
    assert _untouched(tgt) and not ctx.window_manager.timers


def test_bad_input_is_refused_in_invoke_before_any_thread(pair, interactive):
    src, tgt = pair["src"], pair["target"]("PatternTarget")
    ctx = fake_context(src, tgt)
    op = FakeOperator(operators.FMAPS_OT_transfer_vertex_groups, k=K, group_pattern="arm.*")
    assert op.invoke(ctx, event("NONE")) == {"CANCELLED"}
    assert op.texts("ERROR") == ["Source: no vertex groups to transfer match 'arm.*'."]
    assert not ctx.window_manager.timers and not ctx.window_manager.handlers and _untouched(tgt)


def test_esc_before_reading_cancels_with_no_thread(pair, interactive):
    src, tgt = pair["src"], pair["target"]("EarlyTarget")
    ctx = fake_context(src, tgt)
    op = FakeOperator(operators.FMAPS_OT_transfer_segmentation, k=K)
    assert op.invoke(ctx, event("NONE")) == {"RUNNING_MODAL"}
    assert op.modal(ctx, event("ESC", "PRESS")) == {"CANCELLED"}
    assert op._thread is None and not ctx.window_manager.timers and ctx.workspace.status[-1] is None
    assert api.SEGMENT_ATTRIBUTE not in tgt.data.attributes and api.SEGMENT_ATTRIBUTE not in src.data.attributes


def test_headless_invoke_is_synchronous(pair):
    src, tgt = pair["src"], pair["target"]("HeadlessTarget")
    ctx = fake_context(src, tgt)
    op = FakeOperator(operators.FMAPS_OT_transfer_coordinates, k=K)
    assert bpy.app.background and op.invoke(ctx, event("NONE")) == {"FINISHED"}
    assert not ctx.window_manager.handlers and api.COORDINATES_ATTRIBUTE in tgt.data.attributes


def test_operator_record_is_the_record_of_api_compute_map(pair):
    """The operators make the map off the main thread (tasks.solve) through the function api.compute_map
    uses (maps.new_match): what they store is the same."""
    src = pair["src"]
    a, b = pair["target"]("RecordOperator"), pair["target"]("RecordApi")
    select(src, a)
    assert bpy.ops.object.fmaps_compute_map(k=K, orientation="any") == {"FINISHED"}
    api.compute_map(src, b, k=K, orientation="any")
    ra, rb = json.loads(a[api.MAP_KEY]), json.loads(b[api.MAP_KEY])
    for r in (ra, rb):
        r["info"]["blender"].pop("seconds")
        r["info"]["blender"].pop("created")  # when each was made
        r["info"].pop("target")  # the target object's name, the one difference
        r.pop("timings")
    np.testing.assert_allclose(ra.pop("C"), rb.pop("C"), atol=1e-9)
    assert ra == rb
