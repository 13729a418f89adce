"""A layer over one body (clothing, a shell, an inflated export): found in the two spectra and put on the other.

A layer of constant thickness h over a body changes its intrinsic metric most where the body is thin: an arm's
circumference grows by h / r, a finger's doubles. The eigenfunctions along the limbs then sit elsewhere than on
the bare body, and no refinement of an intrinsic map recovers them. Offsetting the bare mesh outward by the same h
makes the two surfaces alike again, so its operators are built on that offset copy (the returned map is still
of the input's vertices).

A layer is told from a difference of build (a heavier person) by where it moves the unit-area spectrum, as
measured on human bodies (FAUST): a build changes the body's proportions, the lowest modes (1-4: the lengths of
trunk and limbs against the area) most; a layer changes the limbs' cross-sections, the modes after them (10-19)
more than the lowest. The thickness is the offset that brings those modes back together. An offset under half an
edge is within the meshing's own resolution and is not applied. A thinner mesh that went through itself (deflated
past its fingers' axes: inside out there) is not offset outward, which would fold those parts further; the other
mesh is offset inward instead, so that its fingers go through themselves alike.
"""

from __future__ import annotations

import numpy as np

from ..geometry.mesh import Mesh
from ..geometry.winding import fast_winding_numbers
from .basis import Basis, unit_basis
from .descriptors import vertex_normals
from .operators import orientation_sign

__all__ = ["LOW_MODES", "LAYER_MODES", "find_layer", "inside_out", "layer_bases", "layer_of", "offset_copy", "valid_layer"]

LOW_MODES = slice(1, 5)  # proportions
LAYER_MODES = slice(10, 20)  # cross-sections of the limbs
_MODES = LAYER_MODES.stop
_MAX_EVALUATIONS = 8
_THICKEST = 0.1  # a layer, in sqrt(area): a tenth is already a coat over a body
_CLOSED = 1e-3  # the layer modes agree to 0.1 %, well inside a meshing's own error
_PROBES = 256  # vertices tested for a surface pushed through itself


def offset_copy(mesh: Mesh, thickness: float) -> Mesh:
    """``mesh`` with every vertex moved outward along its normal by ``thickness`` x sqrt(area) (inward if negative).

    The same faces and vertex order; ``thickness=0`` returns the mesh itself.
    """
    if not thickness:
        return mesh
    return Mesh(mesh.vertices + _welded_normals(mesh) * (thickness * np.sqrt(mesh.area)), mesh.faces, name=mesh.name)


def _welded_normals(mesh: Mesh) -> np.ndarray:
    """Outward vertex normals of the welded surface, the same for the copies of a vertex on a split seam.

    The operator welds those copies; moved apart, they would slit an offset copy open.
    """
    rep = mesh.weld_map()
    return vertex_normals(mesh.vertices, rep[mesh.faces])[rep]


def valid_layer(record) -> bool:
    """Whether ``record`` is None or a layer as a match records it: {"mesh": "source" | "target", "thickness": h != 0}.

    A negative thickness is an inward offset (of the thicker mesh, when the thinner went through itself).
    """
    if record is None:
        return True
    if not isinstance(record, dict) or set(record) != {"mesh", "thickness"} or record["mesh"] not in ("source", "target"):
        return False
    h = record["thickness"]
    return isinstance(h, (int, float, np.integer, np.floating)) and not isinstance(h, bool) and bool(np.isfinite(h) and h != 0)


def _mean_edge(mesh: Mesh) -> float:
    e, _ = mesh.edges()
    return float(np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1).mean()) if len(e) else 0.0


def inside_out(mesh: Mesh) -> bool:
    """Whether part of the surface has been pushed through itself (a body deflated past its fingers' axes).

    There, a point a tenth of an edge off the surface along its normal has winding number -1 (0 outside a body,
    1 inside another part of it); tested at a fixed sample of vertices.
    """
    used = np.unique(mesh.faces)
    if not len(used):
        return False
    pick = used[np.random.default_rng(0).choice(len(used), min(_PROBES, len(used)), replace=False)]
    probes = mesh.vertices[pick] + 0.1 * _mean_edge(mesh) * _welded_normals(mesh)[pick]
    # In the faces' own winding the inside of an inward-wound body is -1: made outward as the normals are.
    sign = orientation_sign(mesh.vertices, mesh.faces)
    return bool((sign * fast_winding_numbers(mesh.vertices, mesh.faces, probes) < -0.5).any())


def _gap(evals_a, evals_b, modes) -> float:
    """Median log ratio of b's unit-area eigenvalues to a's over ``modes``."""
    return float(np.median(np.log(evals_b[modes] / evals_a[modes])))


def _closing_offset(mesh: Mesh, own, other, spectrum, direction: int = 1) -> float | None:
    """The offset h > 0 of ``mesh`` (eigenvalues ``own``) that closes the layer modes' gap to ``other``, or None.

    Outward (``direction`` 1) for the thinner mesh, inward (-1) for the thicker. The gap (median log of other's
    eigenvalues to the offset copy's, signed to start positive) shrinks as h grows. Secant steps from h = 0
    and half an edge, kept inside the bracket once there is one; the first step already tells a gap that no
    offset up to the thickest layer closes (one eigensolve).
    """
    h_min = 0.5 * _mean_edge(mesh) / np.sqrt(mesh.area)
    if not np.isfinite(h_min) or h_min <= 0 or h_min >= _THICKEST:
        return None
    gap0 = _gap(own, other, LAYER_MODES)
    sign = 1.0 if gap0 > 0 else -1.0

    def f(h):
        x = np.asarray(spectrum(offset_copy(mesh, direction * h)), float)
        return sign * _gap(x, other, LAYER_MODES) if len(x) >= _MODES and x[1] > 0 else -np.inf

    f_min = f(h_min)
    if not f_min > 0:
        return None  # the layer is thinner than half an edge
    points = [(0.0, sign * gap0), (h_min, f_min)]
    lo, hi = h_min, None
    for _ in range(_MAX_EVALUATIONS - 1):
        (h0, f0), (h1, f1) = points[-2], points[-1]
        h = h1 - f1 * (h1 - h0) / (f1 - f0) if f1 != f0 and np.isfinite(f1) else np.inf
        if hi is not None and not lo < h < hi:
            h = 0.5 * (lo + hi)
        elif hi is None and not (np.isfinite(h) and lo < h <= _THICKEST):
            return None  # the gap does not close up to the thickest layer: not a layer
        f_h = f(h)
        points.append((h, f_h))
        lo, hi = (h, hi) if f_h > 0 else (lo, h)
        if abs(f_h) < _CLOSED or abs(h - h1) <= 0.02 * h:
            return h
    return None if hi is None else min(points[1:], key=lambda p: abs(p[1]))[0]  # the evaluated offset nearest the root


def find_layer(evals_source, evals_target, source: Mesh, target: Mesh, spectrum,
               inside=None) -> tuple[str, float] | None:
    """("source" or "target", thickness in sqrt(area) of that mesh) of the offset that makes the two alike.

    None when the two do not differ by a layer. ``evals_*``: unit-area eigenvalues (at least 20) of the operator
    copies ``source`` and ``target``; ``spectrum(mesh)``: the first 20 unit-area eigenvalues of a mesh, built as
    those were. The thinner mesh is offset outward (thickness > 0): an inward offset of the thicker would push its
    thin parts (fingers) through themselves. Unless the thinner has gone through itself already: then the thicker
    is offset inward (thickness < 0), to go through itself alike. ``inside``: (source, target) :func:`inside_out`
    when already known, else None.
    """
    ls, lt = np.asarray(evals_source, float), np.asarray(evals_target, float)
    if min(len(ls), len(lt)) < _MODES or min(ls[1], lt[1]) <= 0:
        return None
    gap = _gap(ls, lt, LAYER_MODES)  # > 0: the target's limbs are thicker than the source's
    thin, thick = [("source", source, ls, lt), ("target", target, lt, ls)][:: 1 if gap > 0 else -1]
    if inside_out(thin[1]) if inside is None else inside[0 if thin[0] == "source" else 1]:
        # Thinner because it went through itself (deflated past its fingers' axes): offset outward, those parts
        # would only fold further, and the folds move the lowest modes too, so the build test cannot apply. The
        # thicker one pushed inward by the same layer goes through itself alike.
        h = _closing_offset(*thick[1:], spectrum, direction=-1)
        return None if h is None else (thick[0], -float(h))
    if abs(gap) <= abs(_gap(ls, lt, LOW_MODES)):
        return None  # proportions differ at least as much: a build, not a layer
    h = _closing_offset(*thin[1:], spectrum)
    return None if h is None else (thin[0], float(h))


def layer_of(bs: Basis, bt: Basis, source: Mesh, target: Mesh, weights: str, cache_dir=None,
             inside=None) -> tuple[str, float] | None:
    """:func:`find_layer` of two unit-area bases of the operator copies, their Laplacians of kind ``weights``.

    The offset copies' spectra are cached in ``cache_dir`` like bases, so a map made again pays no eigensolve.
    """
    return find_layer(bs.evals, bt.evals, source, target,
                      lambda mesh: unit_basis(mesh, None, _MODES, weights, cache_dir, "layer").evals, inside)


def layer_bases(bs: Basis, bt: Basis, source: Mesh, target: Mesh, k: int, weights: str, cache_dir=None) -> tuple:
    """(bs, bt) with one mesh's unit-area basis rebuilt on its offset copy when a layer is found (:func:`find_layer`)."""
    layer = layer_of(bs, bt, source, target, weights, cache_dir)
    if layer is not None:
        role, h = layer
        mesh = offset_copy(source if role == "source" else target, h)
        rebuilt = unit_basis(mesh, None, k, weights, cache_dir, role)
        bs, bt = (rebuilt, bt) if role == "source" else (bs, rebuilt)
    return bs, bt
