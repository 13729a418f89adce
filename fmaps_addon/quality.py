"""How far to trust a map, for the artist.

The core's verdict (``match.info["quality"]``: "good", "doubtful" or "failed" with its reasons) in the reports,
the per-vertex confidence as colours and as a selection, the stored map's summary for the panel, and the refusal
of targets too small to match.
"""

from __future__ import annotations

import numbers
import time

import numpy as np

from . import maps, mesh_io, store

__all__ = ["CONFIDENCE_ATTRIBUTE", "MIN_VERTICES", "age_text", "check_k_precise", "check_matchable", "confidence_colours",
           "refusal",
           "report_lines", "select_below", "summary", "verdict", "write_confidence_colours"]

CONFIDENCE_ATTRIBUTE = "fmaps_confidence"  # FLOAT_COLOR, red = doubtful -> green = confident (optional)
MIN_VERTICES = 20  # fewer vertices carry no shape a functional map could match


def check_k_precise(k, k_precise):
    """Raise AddonError unless ``k_precise`` is None (no precision stage) or a whole number above ``k``."""
    if k_precise is None:
        return
    whole = isinstance(k_precise, numbers.Integral) and not isinstance(k_precise, bool)
    if not whole or int(k_precise) <= int(k):
        raise mesh_io.AddonError(f"precision functions (k_precise) must be a whole number above the eigenfunctions "
                                 f"k = {int(k)}, got {k_precise!r}; set it higher or turn the precise map off.")


def check_matchable(obj, k, k_precise=None):
    """Raise AddonError when the mesh object ``obj`` has too few vertices to be matched with ``k`` eigenfunctions.

    Too few: fewer than MIN_VERTICES, fewer than k, or fewer than ``k_precise`` (the precise map's size) if given.
    """
    n = len(obj.data.vertices)
    name, size = ("k_precise", int(k_precise)) if k_precise is not None and int(k_precise) > int(k) else ("k", int(k))
    if n < max(MIN_VERTICES, size):
        need = f"at least {MIN_VERTICES}" + (f" and at least {name} = {size}" if size > MIN_VERTICES else "")
        raise mesh_io.AddonError(f"{obj.name}: {n} vertices are too few to match ({need}); use a finer mesh "
                                 "or fewer eigenfunctions.")


def verdict(match):
    """(verdict, reasons) of a Match.

    "good", "doubtful", "failed", or "unknown" for a map stored before fmaps_core judged maps.
    """
    q = (getattr(match, "info", None) or {}).get("quality") or {}
    return str(q.get("verdict", "unknown")), [str(r) for r in q.get("reasons", [])]


def report_lines(name, match):
    """The report lines of one target's map.

    A WARNING naming the target and the reasons when the verdict is not good, nothing otherwise (the INFO line
    then says "verdict good").
    """
    v, reasons = verdict(match)
    if v in ("good", "unknown"):
        return []
    why = "; ".join(reasons) or "no reason given"
    advice = (" Check the weights there (Select Doubtful Vertices) or paint fmaps: hint groups on both meshes."
              if v == "doubtful" else " The shapes may be too unlike to match; fmaps: hint groups may help.")
    return [("WARNING", f"{name}: the map is {v}: {why}.{advice}")]


WRITE_ANYWAY = "set Write Anyway to write them all the same"  # the operators' way past a refusal


def refusal(jobs_and_matches, verdicts=("failed",), *, source_name=None, written="no weights were written",
            anyway=WRITE_ANYWAY):
    """The AddonError refusing to write through the maps whose verdict is one of ``verdicts``, or None.

    ``jobs_and_matches``: (target name, Match) pairs; ``source_name`` is named in the message when given;
    ``anyway`` says how to write all the same (or a dict: verdict -> how, for that verdict).
    """
    bad = [(name, *verdict(m)) for name, m in jobs_and_matches if verdict(m)[0] in verdicts]
    if not bad:
        return None
    what = "; ".join(f"{name}: {', '.join(reasons) or 'no reason given'}" for name, _, reasons in bad)
    source = f" from {source_name}" if source_name else ""
    worst = "failed" if any(v == "failed" for _, v, _ in bad) else "doubtful"
    anyway = anyway[worst] if isinstance(anyway, dict) else anyway
    if worst == "failed":
        return mesh_io.AddonError(f"the map{source} failed ({what}); {written}. The shapes may be too unlike to "
                                  f"match: paint fmaps: hint groups on both, or {anyway}.")
    return mesh_io.AddonError(f"the map{source} is doubtful ({what}); {written}. Compute and store the map to see "
                              "where (its confidence), paint fmaps: hint groups on both meshes there, or "
                              f"{anyway}.")


def confidence_colours(confidence):
    """RGB (n, 3): red (0) through yellow (0.5) to green (1)."""
    c = np.clip(np.asarray(confidence, float), 0.0, 1.0)
    return np.column_stack([np.minimum(1.0, 2.0 * (1.0 - c)), np.minimum(1.0, 2.0 * c), np.zeros_like(c)])


def write_confidence_colours(mesh, confidence):
    """The FLOAT_COLOR point attribute ``fmaps_confidence`` from the confidence (n,) in [0, 1]."""
    return mesh_io.write_color_attribute(mesh, CONFIDENCE_ATTRIBUTE, confidence_colours(confidence))


def stored_confidence(obj):
    """The confidence (n,) stored with the object's map (FLOAT point attribute), or None."""
    return mesh_io.read_float_attribute(obj.data, store.CONFIDENCE_VALUE_ATTRIBUTE)


def select_below(obj, threshold):
    """Select exactly the vertices whose stored confidence is below ``threshold``, the others deselected.

    In Edit mode with the edges and faces between them, in Object mode as the vertices' selection flags. Returns
    how many, or None when the object has no stored confidence.
    """
    import bpy

    me = obj.data
    if obj.mode == "EDIT":  # the mesh's data lives in the edit BMesh meanwhile
        import bmesh

        bm = bmesh.from_edit_mesh(me)
        layer = bm.verts.layers.float.get(store.CONFIDENCE_VALUE_ATTRIBUTE)
        if layer is None:
            return None
        sel = np.array([v[layer] for v in bm.verts], dtype=np.float32) < float(threshold)
        # BMesh flushes a face's or edge's flag down to its vertices: everything off first, then up from the vertices.
        for seq in (bm.faces, bm.edges, bm.verts):
            for x in seq:
                x.select = False
        for v, s in zip(bm.verts, sel.tolist(), strict=True):
            if s:
                v.select = True
        for seq in (bm.edges, bm.faces):
            for x in seq:
                if all(v.select for v in x.verts):
                    x.select = True
        bmesh.update_edit_mesh(me)
        return int(sel.sum())
    c = stored_confidence(obj)
    if c is None:
        return None
    sel = c.astype(np.float32) < float(threshold)
    # Object mode: the vertex flags only (in bpy 5.0 setting edge flags in bulk crashes); Edit mode, entered
    # in vertex select mode, shows exactly these vertices.
    me.vertices.foreach_set("select", sel)
    me.update()
    bpy.context.view_layer.update()
    return int(sel.sum())


def age_text(created, now=None):
    """How long ago ``created`` (seconds since the epoch) was: "just now", "3 min ago", "2 h ago", "4 days ago"."""
    s = max(0.0, (time.time() if now is None else now) - float(created))
    if s < 60:
        return "just now"
    if s < 3600:
        return f"{int(s // 60)} min ago"
    if s < 86400:
        return f"{int(s // 3600)} h ago"
    days = int(s // 86400)
    return f"{days} day{'s' if days > 1 else ''} ago"


_SUMMARIES = {}  # (object name, stored JSON) -> summary: the panel redraws often, the JSON changes rarely


def summary(obj):
    """What the panel shows of the map stored on ``obj``.

    {"source", "k" (C's size), "precise", "verdict", "reasons", "age"}, or None when it has none; {"error": ...}
    when it cannot be read.
    """
    raw = obj.get(store.MAP_KEY) if obj is not None and obj.type == "MESH" else None
    if not isinstance(raw, str):
        return None
    key = (obj.name, raw)
    if key not in _SUMMARIES:
        try:
            m = store.read_match(obj)
        except mesh_io.AddonError as exc:
            out = {"error": str(exc)}
        else:
            if m is None:
                return None
            made = m.info.get("blender", {})
            v, reasons = verdict(m)
            out = {"source": made.get("source", "?"), "k": int(max(m.C.shape)), "precise": maps.made_k_precise(made) is not None,
                   "verdict": v, "reasons": reasons, "created": made.get("created")}
        _SUMMARIES.clear()  # one entry: the active object's
        _SUMMARIES[key] = out
    out = dict(_SUMMARIES[key])
    if out.get("created") is not None:
        out["age"] = age_text(out["created"])
    elif "error" not in out:
        out["age"] = "unknown"
    return out
