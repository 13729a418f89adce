"""A Laplacian for non-manifold and badly triangulated meshes (Sharp & Crane 2020), in numpy/scipy.

"A Laplacian for Nonmanifold Triangle Meshes": the cotangent Laplacian of the intrinsic Delaunay
triangulation of the mesh's tufted cover.

1. Tufted cover (§4.1): every face gets a front and a back copy; around each edge the copies are glued in
   the angular order of the faces about that edge, so every edge has exactly two sides. A manifold mesh
   becomes two copies of itself (open boundaries glued front to back, i.e. natural Neumann conditions).
2. Mollification (§4.5): all edge lengths grow by the smallest epsilon that makes every triangle satisfy
   the triangle inequality with margin delta, so zero-area faces get a well-defined geometry.
3. Intrinsic Delaunay (§3.2, §4.2): edge flips on the edge-length mesh until every edge is Delaunay
   (opposite angles sum to at most pi); the cotangent weights are then all non-negative (Bobenko &
   Springborn 2007), so the operator is a positive semi-definite M-matrix.
Both copies contribute, so the stiffness and mass are halved at the end.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .cotangent import mass_from_corners, weights_from_cotangents

__all__ = ["robust_laplacian", "tufted_cover", "intrinsic_delaunay"]

_BACK_CORNER = (2, 1, 0)  # back copy (v0, v2, v1): the halfedge of front corner c is back corner 2 - c


def tufted_cover(vertices: ArrayLike, faces: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Build the halfedge connectivity of the tufted cover (§4.1).

    Copy 2f of face f is (v0, v1, v2), copy 2f+1 is (v0, v2, v1); halfedge 3t + c of copy t runs from
    corner c to corner c+1. Around an edge {a, b} (a < b) the faces are sorted by angle about a->b; the
    side of face f_i facing f_{i+1} (its copy running a->b) is glued to the side of f_{i+1} facing f_i
    (its copy running b->a), which keeps the cover consistently oriented.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
    faces : array_like of int, shape (m, 3)
        Faces without a repeated vertex.

    Returns
    -------
    tris : ndarray of int, shape (2m, 3)
        Vertices of the cover's triangles.
    twin : ndarray of int, shape (6m,)
        ``twin[h]`` is the halfedge glued to halfedge h (an involution).
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    m = len(f)
    tris = np.empty((2 * m, 3), np.int64)
    tris[0::2] = f
    tris[1::2] = f[:, [0, 2, 1]]
    corner = np.tile(np.arange(3), m)
    face = np.repeat(np.arange(m), 3)
    src = f[face, corner]
    dst = f[face, (corner + 1) % 3]
    opp = f[face, (corner + 2) % 3]
    h_front = 6 * face + corner
    h_back = 6 * face + 3 + np.take(_BACK_CORNER, corner)
    forward = src < dst  # the front copy runs a->b
    a, b = np.minimum(src, dst), np.maximum(src, dst)
    h_ab = np.where(forward, h_front, h_back)
    h_ba = np.where(forward, h_back, h_front)
    key = a * (int(b.max()) + 1) + b
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    new_edge = np.r_[True, key_s[1:] != key_s[:-1]]
    start = np.flatnonzero(new_edge)
    group = np.cumsum(new_edge) - 1
    size = np.diff(np.r_[start, len(order)])
    # Order the faces of each edge by angle about it, in a frame fixed per edge by its first face. One or
    # two faces glue the same way in any order, so only non-manifold edges need the angles.
    many = np.flatnonzero(size[group] > 2)
    if many.size:
        fm, g = order[many], group[many]
        e = v[b[fm]] - v[a[fm]]
        e /= np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-300)
        u = v[opp[fm]] - v[a[fm]]
        u -= (u * e).sum(1, keepdims=True) * e
        first = np.searchsorted(many, start[g])  # the edge's first face, within this subset
        x = u[first]
        y = np.cross(e, x)
        angle = np.arctan2((u * y).sum(1), (u * x).sum(1))
        order[many] = fm[np.lexsort((angle, g))]  # by edge, then by angle about it
    pos = np.arange(len(order)) - start[group]
    nxt = start[group] + (pos + 1) % size[group]
    twin = np.empty(6 * m, np.int64)
    twin[h_ab[order]] = h_ba[order[nxt]]
    twin[h_ba[order[nxt]]] = h_ab[order]
    return tris, twin


def _cotangents(l0, l1, l2):
    """Cotangents of the corners opposite sides l0, l1, l2 and the area (Heron, stable form)."""
    s = np.sort(np.stack([l0, l1, l2]), axis=0)[::-1]  # a >= b >= c
    a, b, c = s
    area = 0.25 * np.sqrt(np.maximum((a + (b + c)) * (c - (a - b)) * (c + (a - b)) * (a + (b - c)), 0.0))
    safe = np.where(area > 0, area, 1.0)
    cots = [(ll1 * ll1 + ll2 * ll2 - ll0 * ll0) / (4.0 * safe) for ll0, ll1, ll2 in ((l0, l1, l2), (l1, l2, l0), (l2, l0, l1))]
    cot = np.stack(cots, axis=1)
    cot[area <= 0] = 0.0
    return cot, area


def _flipped_diagonal(lij, ljk, lki, lil, llj):
    """Length d of the other diagonal k-l of triangles ijk and jil laid flat on either side of edge ij.

    Also whether the flip is possible (d satisfies both new triangle inequalities, d > 0); scalars or
    arrays.
    """
    xk = (lki * lki - ljk * ljk + lij * lij) / (2.0 * lij)
    yk = np.sqrt(np.maximum(lki * lki - xk * xk, 0.0))
    xl = (lil * lil - llj * llj + lij * lij) / (2.0 * lij)
    yl = -np.sqrt(np.maximum(lil * lil - xl * xl, 0.0))
    d = np.sqrt((xk - xl) ** 2 + (yk - yl) ** 2)
    return d, (d < lki + lil) & (d < ljk + llj) & (d > 0.0)


def _intrinsic_delaunay_loop(tris, twin, length, max_flips=None, edges=None):
    """Flip edges one at a time from a stack: the reference loop, same contract as :func:`intrinsic_delaunay`.

    ``edges`` (halfedge ids) replaces the first pass: only those edges start on the stack (used to
    finish a remainder of the rounds).
    """
    tri = tris.ravel().tolist()  # tri[3t + c]: vertex at corner c of triangle t
    tw = twin.tolist()
    ln = np.asarray(length, float).tolist()
    nh = len(tw)
    max_flips = 20 * nh if max_flips is None else max_flips

    def cot_opp(h):
        # Cotangent of the corner opposite halfedge h in its triangle: (b^2 + c^2 - a^2) / (4 A).
        t = h - h % 3
        n1 = t + (h - t + 1) % 3
        n2 = t + (h - t + 2) % 3
        a, b, c = ln[h], ln[n1], ln[n2]
        s = 0.5 * (a + b + c)
        q = s * (s - a) * (s - b) * (s - c)
        if q <= 0.0:
            return -1e300 if a >= max(b, c) else 1e300  # flat triangle: angle pi opposite the longest side
        return (b * b + c * c - a * a) / (4.0 * q**0.5)

    if edges is None:
        # First pass vectorised: only edges failing the test enter the stack.
        L = np.asarray(ln).reshape(-1, 3)
        cot, _ = _cotangents(L[:, 0], L[:, 1], L[:, 2])
        # cot[:, i] is the corner opposite side i; side i of triangle t is halfedge 3t + i.
        co = cot.ravel()
        bad = np.flatnonzero(co + co[np.asarray(twin)] < -1e-12)
    else:
        bad = np.asarray(edges, np.int64)
    # The stack holds edge ids: a flip moves halfedges to new slots, edge ids stay with their edges.
    first = np.flatnonzero(np.arange(nh) < np.asarray(twin))
    edge_arr = np.empty(nh, np.int64)
    edge_arr[first] = np.arange(len(first))
    edge_arr[np.asarray(twin)[first]] = np.arange(len(first))
    edge_of = edge_arr.tolist()
    slot = first.tolist()  # one halfedge slot of each edge
    stack = sorted({edge_of[int(h)] for h in bad})
    on_stack = bytearray(len(slot))
    for e in stack:
        on_stack[e] = 1
    flips = 0
    while stack and flips < max_flips:
        e = stack.pop()
        on_stack[e] = 0
        h = slot[e]
        t = tw[h]
        if cot_opp(h) + cot_opp(t) >= -1e-12:
            continue
        A, B = h - h % 3, t - t % 3
        if A == B:
            continue  # an edge with both sides in one triangle cannot be flipped
        a1, a2 = A + (h - A + 1) % 3, A + (h - A + 2) % 3  # j->k, k->i
        b1, b2 = B + (t - B + 1) % 3, B + (t - B + 2) % 3  # i->l, l->j
        i, j = tri[h], tri[a1]
        k, lv = tri[a2], tri[b2]
        d, ok = _flipped_diagonal(ln[h], ln[a1], ln[a2], ln[b1], ln[b2])
        if not ok:
            continue  # numerically unflippable; leave it
        d = float(d)
        old = {a1: B + 2, a2: A + 1, b1: A + 2, b2: B + 1}  # where the four outer halfedges go
        outer = [(old[x], old.get(tw[x], tw[x]), ln[x], edge_of[x]) for x in (a1, a2, b1, b2)]
        tri[A], tri[A + 1], tri[A + 2] = lv, k, i  # A = (l, k, i): l->k, k->i, i->l
        tri[B], tri[B + 1], tri[B + 2] = k, lv, j  # B = (k, l, j): k->l, l->j, j->k
        tw[A], tw[B] = B, A
        ln[A] = ln[B] = d
        edge_of[A] = edge_of[B] = e
        slot[e] = A
        for new, new_twin, lx, ex in outer:
            tw[new] = new_twin
            tw[new_twin] = new
            ln[new] = lx
            edge_of[new] = ex
            slot[ex] = new
            if not on_stack[ex]:
                on_stack[ex] = 1
                stack.append(ex)
        flips += 1
    return np.asarray(tri, np.int64).reshape(-1, 3), np.asarray(ln), flips, np.asarray(tw, np.int64)


_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])


def _side_cots(L):
    """Cotangent of the corner opposite each side of triangles with side lengths L (n, 3).

    (b^2 + c^2 - a^2) / (4 A) with Heron's area; a flat triangle has angle pi opposite its longest side
    (cot -1e300) and 0 at the others (+1e300), as in the reference loop. In place where it can: this
    runs on every triangle of the cover once.
    """
    a, b, c = L[:, 0], L[:, 1], L[:, 2]
    s = a + b
    s += c
    s *= 0.5
    q = s - a
    q *= s
    tmp = s - b
    q *= tmp
    np.subtract(s, c, out=tmp)
    q *= tmp  # (4 A)^2 / 16
    flat = q <= 0.0
    any_flat = flat.any()
    if any_flat:
        q[flat] = 1.0
    np.sqrt(q, out=q)
    np.divide(0.25, q, out=q)  # 1 / (4 A)
    cot = L * L
    np.add(cot[:, 0], cot[:, 1], out=tmp)
    tmp += cot[:, 2]
    cot *= -2.0
    cot += tmp[:, None]
    cot *= q[:, None]
    if any_flat:
        Lf = L[flat]
        cot[flat] = np.where(Lf >= Lf.max(axis=1, keepdims=True), -1e300, 1e300)
    return cot


def _priority(h):
    """Give halfedges a fixed pseudo-random order (Knuth's multiplicative hash, a bijection below 2^32).

    Then the independent set of a round is not one edge per chain of increasing ids.
    """
    return (h * 2654435761) & 0xFFFFFFFF


def intrinsic_delaunay(tris: ArrayLike, twin: ArrayLike, length: ArrayLike, max_flips: int | None = None,
                       max_slow_rounds: int = 32) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """Flip edges of an edge-length mesh until all are Delaunay (§3.2, §4.2).

    ``length[h]`` is the length of halfedge h's edge (equal for twins). An edge is flipped when the two
    angles opposite it sum to more than pi, i.e. cot(alpha) + cot(beta) < 0; such a flip always yields
    two valid triangles, and the process ends (Bobenko & Springborn 2007).

    The flips run in rounds of numpy operations: each round flips an independent set of the non-Delaunay
    edges (no two share a triangle: every triangle keeps its candidate of lowest :func:`_priority`, so a
    round flips at least one edge), then rechecks only the outer edges of the flipped pairs and the
    candidates that lost. The result may differ from the one-edge loop only where the Delaunay
    triangulation is not unique (co-circular points); its cotangent Laplacian is the same. Once more than
    ``max_slow_rounds`` rounds have flipped fewer than 4 edges each, the remaining candidates go to that
    loop (a slow round costs as much as a few dozen flips there). Halfedge 3t + c runs corner c -> c+1; an
    edge with both sides in one triangle is never flipped; a flip that is numerically impossible is skipped.

    Parameters
    ----------
    tris : array_like of int, shape (t, 3)
        Triangles, e.g. from :func:`tufted_cover`.
    twin : array_like of int, shape (3t,)
        Twin of every halfedge.
    length : array_like, shape (3t,)
        Length of every halfedge's edge (equal for twins), satisfying the triangle inequalities.
    max_flips : int, optional
        Upper bound on the number of flips (default 20 per halfedge).
    max_slow_rounds : int, optional
        Rounds of fewer than 4 flips before the one-edge loop takes over.

    Returns
    -------
    tris : ndarray of int, shape (t, 3)
    length : ndarray, shape (3t,)
    n_flips : int
    twin : ndarray of int, shape (3t,)
        The flipped mesh, in the same layout as the input.
    """
    tri = np.array(tris, np.int64).ravel()  # tri[3t + c]: vertex at corner c of triangle t
    tw = np.array(twin, np.int64)
    ln = np.array(length, float)
    nh = len(tw)
    max_flips = 20 * nh if max_flips is None else max_flips
    pos = np.arange(nh)  # where a halfedge moves in the current round (identity outside it)
    best = np.full(nh // 3, np.iinfo(np.int64).max)  # lowest priority of a candidate per triangle
    cand = np.flatnonzero(pos < tw)  # one halfedge per edge
    flips = rounds = slow = 0
    while cand.size and flips < max_flips:
        if slow > max_slow_rounds:
            tris_, ln, more, tw = _intrinsic_delaunay_loop(tri.reshape(-1, 3), tw, ln, max_flips - flips, cand)
            return tris_, ln, flips + more, tw
        rounds += 1
        h = cand
        t = tw[h]
        A, B = h - h % 3, t - t % 3
        if rounds == 1:  # every edge: the cotangents of all triangles at once, in place
            co = _side_cots(ln.reshape(-1, 3)).ravel()
            cot_sum = co[h] + co[t]
        else:  # the two triangles of each candidate
            co = _side_cots(ln[np.concatenate([A, B])[:, None] + np.arange(3)]).ravel()
            at = 3 * np.arange(len(h))
            cot_sum = co[at + h - A] + co[3 * len(h) + at + t - B]
        ok = (cot_sum < -1e-12) & (A != B)
        h, t, A, B = h[ok], t[ok], A[ok], B[ok]
        a1, a2 = A + _NEXT[h - A], A + _PREV[h - A]  # j->k, k->i
        b1, b2 = B + _NEXT[t - B], B + _PREV[t - B]  # i->l, l->j
        d, ok = _flipped_diagonal(ln[h], ln[a1], ln[a2], ln[b1], ln[b2])  # where not ok: unflippable, left
        h, t, A, B, a1, a2, b1, b2, d = (x[ok] for x in (h, t, A, B, a1, a2, b1, b2, d))
        if not h.size:
            break
        # Independent set: an edge flips when it has the lowest priority in both its triangles.
        pr = _priority(h)
        T = A // 3, B // 3
        np.minimum.at(best, T[0], pr)
        np.minimum.at(best, T[1], pr)
        win = (best[T[0]] == pr) & (best[T[1]] == pr)
        best[T[0]] = best[T[1]] = np.iinfo(np.int64).max
        lose = h[~win]
        if flips + int(win.sum()) > max_flips:
            win[np.flatnonzero(win)[max_flips - flips:]] = False
        h, t, A, B, a1, a2, b1, b2, d = (x[win] for x in (h, t, A, B, a1, a2, b1, b2, d))
        i, j, k, lv = tri[h], tri[a1], tri[a2], tri[b2]
        # New A = (l, k, i) and B = (k, l, j); the old halfedges move to their new slots all at once.
        old = np.concatenate([h, a2, b1, t, b2, a1])
        new = np.concatenate([A, A + 1, A + 2, B, B + 1, B + 2])
        pos[old] = new
        tw_old, ln_old = tw[old], ln[old]
        tw[new] = pos[tw_old]
        ln[new] = ln_old
        # A twin outside the flipped triangles now points at the new slot (a twin inside them got its
        # value in the line above; if it kept its slot, that value is this one).
        stays = pos[tw_old] == tw_old
        tw[tw_old[stays]] = new[stays]
        pos[old] = old
        ln[A] = ln[B] = d
        tri[A], tri[A + 1], tri[A + 2] = lv, k, i
        tri[B], tri[B + 1], tri[B + 2] = k, lv, j
        flips += len(h)
        slow += len(h) < 4
        # Recheck the four outer edges of each flip and the candidates that lost this round.
        cand = np.concatenate([A + 1, A + 2, B + 1, B + 2, lose])
        cand = np.unique(np.minimum(cand, tw[cand]))
    return tri.reshape(-1, 3), ln, flips, tw


def robust_laplacian(vertices: ArrayLike, faces: ArrayLike, mass: str = "voronoi", n_vertices: int | None = None,
                     mollify: float = 1e-5, return_info: bool = False) -> tuple:
    """Stiffness (sparse, PSD, non-negative edge weights) and lumped mass of the tufted intrinsic Delaunay mesh.

    Faces with a repeated vertex are dropped (they have no area); zero-area faces with three distinct
    vertices are kept and mollified. Both copies of the cover contribute, so stiffness and mass are
    halved; the mass sums to the (mollified) area of the mesh.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
    faces : array_like of int, shape (m, 3)
    mass : {"voronoi", "barycentric"}, optional
        Lumped mass of the intrinsic triangles.
    n_vertices : int, optional
        Size of the operator (default ``len(vertices)``).
    mollify : float, optional
        Mollification margin delta relative to the mean edge length (§4.5).
    return_info : bool, optional
        Also return a dict with the number of flips, the mollification epsilon and the cover size.

    Returns
    -------
    L : scipy.sparse.csc_matrix, shape (n_vertices, n_vertices)
    mass : ndarray, shape (n_vertices,)
    info : dict
        Only with ``return_info=True``: keys "flips", "mollify_epsilon", "cover_triangles".
    """
    import scipy.sparse as sp

    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    n = len(v) if n_vertices is None else n_vertices
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    tris, twin = tufted_cover(v, f)
    side = np.linalg.norm(v[f[:, [1, 2, 0]]] - v[f], axis=2)  # side c of a face: corner c -> c+1
    h_len = np.empty((2 * len(f), 3))  # halfedge 3t + c of the cover; the back copy runs v0->v2->v1
    h_len[0::2], h_len[1::2] = side, side[:, ::-1]
    # Mollification: smallest eps with l_a + l_b - l_c >= delta in every triangle after l += eps.
    delta = mollify * float(h_len.mean()) if h_len.size else 0.0
    slack = h_len.sum(axis=1, keepdims=True) - 2.0 * h_len  # l_a + l_b - l_c for each side c
    eps = max(0.0, float((delta - slack).max())) if slack.size else 0.0
    h_len = (h_len + eps).ravel()
    tris, h_len, flips, twin = intrinsic_delaunay(tris, twin, h_len)
    H = h_len.reshape(-1, 3)
    # Side c runs corner c -> c+1, so it is opposite corner c+2; reorder to "opposite corner i".
    opp = H[:, [1, 2, 0]]
    cot, area = _cotangents(opp[:, 0], opp[:, 1], opp[:, 2])
    W = weights_from_cotangents(tris, cot, n)
    L = (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W) * 0.5
    m = 0.5 * mass_from_corners(tris, cot, opp**2, area, mass, n)
    if return_info:
        return L.tocsc(), m, {"flips": flips, "mollify_epsilon": eps, "cover_triangles": len(tris)}
    return L.tocsc(), m
