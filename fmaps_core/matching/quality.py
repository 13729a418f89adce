"""How far to trust a map.

A verdict ("good", "doubtful", "failed") with its reasons and figures, and a confidence in [0, 1] per
target vertex.

Everything is measured on the main surface of each mesh (the connected parts of at least MAIN_PART_SHARE
of the largest part's area, by the bases' lumped masses), in units of the square root of that area, so
loose vertices, eyes and buttons neither count nor change the scale, and rigid motion and scale change
nothing. The figures:

- height misfit: how badly the point map preserves fine local extrinsic surface heights (integral invariants,
  as :func:`fmaps_core.spectral.descriptors.height_functions`), relative to their variance: a cat on a man;
- descriptor misfit: the same for the wave kernel signature (intrinsic);
- orthonormality error of C (on its first ORTHO_K modes): a functional map between near-isometric
  shapes is near orthonormal;
- coverage: the share of the source's main area within COVER_RADIUS of an image point (a map that folds
  the target onto part of the source leaves the rest uncovered);
- tear: the share of the target's edge length whose two ends land more than TEAR_RADIUS apart;
- orientation: the area-weighted balance (+1 all, -1 none) of image triangles that keep their side
  (outward normals), i.e. whether left and right are kept: a mirrored map of a body scores near -1.

The confidence of a target vertex falls with the tearing, the stretch or collapse of the map and the
descriptor misfit around it (heights are too noisy vertex by vertex), smoothed over about SMOOTH_RADIUS
by heat diffusion in the target basis. Vertices off the main surface take the confidence of their nearest
main-surface vertex.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..geometry.mesh import Mesh
from ..geometry.neighbors import nearest_neighbors
from ..parallel import fork_map
from ..spectral.basis import Basis
from ..spectral.descriptors import ball_heights, vertex_normals, wks

__all__ = ["COMPARED", "THRESHOLDS", "Judge", "assess", "attach", "beats", "height_radii", "verdict"]

MAIN_PART_SHARE = 0.1  # parts smaller than this share of the largest are eyes, buttons, props: not judged
ORTHO_K = 30  # orthonormality is judged on the coarse modes, which any sound map must carry over
COVER_RADIUS = 0.05  # of sqrt(area): a source point this close to an image is covered
ORIENT_SMOOTH = 0.25  # the images are smoothed over half SMOOTH_RADIUS before their triangles' sides are read
MISFIT_CLIP = 4.0  # a vertex's misfit counts at most this much (two unrelated values differ by about 2)
N_COVER = 1000  # source points drawn by area to measure the coverage (+-1.5% at this count)
TEAR_RADIUS = 0.1  # of sqrt(area): an edge whose ends land further apart is torn (the selection's seam radius)
SMOOTH_RADIUS = 0.05  # of sqrt(area): confidence is a local figure at about a hand's size on a body
N_WKS = 30  # energies of the wave kernel signature compared
# The signature is read in at most the first WKS_K eigenfunctions, the default k at which THRESHOLDS were set:
# its bands span the spectrum it is given, so a larger basis (k_precise) sharpens them and raises the misfit of
# the same map. Nor beyond what the coarser mesh resolves: eigenfunction j of a mesh of n vertices has a
# wavelength of about 1.65 sqrt(n / j) edge lengths (Weyl's law, lambda_j ~ 4 pi j / area), and with fewer than
# SAMPLES_PER_WAVELENGTH two meshings of one surface disagree on it (the true map of two 1,500-vertex meshings:
# misfit 0.89 in 100 functions, 0.25 in 50).
WKS_K = 100
SAMPLES_PER_WAVELENGTH = 10.0
# Confidence = exp(-badness), badness = TEAR_WEIGHT x the local torn share of edge length + how far the local
# stretch (image / target edge length, smoothed) is beyond a factor STRETCH_FREE either way + the local WKS
# misfit / MISFIT_SCALE: a vertex whose edges are all torn gets exp(-4) = 0.02; right maps stretch vertex maps
# up to about 2x (coarser or finer source); an unrelated descriptor (misfit 2) alone costs 0.6.
TEAR_WEIGHT = 4.0
STRETCH_FREE = 2.0
MISFIT_SCALE = 4.0
# Heights in balls of these radii (of sqrt(area)): small, to see noses, toes and the front of a body from its
# back, and not changed by the pose (at 0.16 an arm held near the body changes them: misfit of the true map 1.7
# on FAUST 027 -> 015); HEIGHT_QUERIES balls over up to HEIGHT_PROBES points (every vertex of a FAUST body: with
# 1600 the sampling alone gave the same surface, remeshed, a misfit of 0.74, now 0.12), fitted in HEIGHT_K
# eigenfunctions.
HEIGHT_RADII = (0.02, 0.04)
# A ball must hold about this many vertices of the coarser mesh, or its mean height is the meshing's, not the
# shape's (two meshings of one coarse surface disagree): radii grow to sqrt(BALL_VERTICES / (pi n)) of sqrt(area).
BALL_VERTICES = 8
HEIGHT_K = 50
HEIGHT_QUERIES = 1500
HEIGHT_PROBES = 8000

# The verdict. Each figure has a "doubtful" and a "failed" bar; the worst one decides. Calibrated on
# benchmarks/damage.py (FAUST / FAUST-LPS pairs, damaged and not, and pairs without correspondence);
# see docs/benchmarks.md for the confusion table.
THRESHOLDS = {
    # maps with error < 5: at most 0.68 (deflated, remeshed targets); bodies turned or mirrored and unrelated shapes
    # (cat, lion onto a man) 0.88-1.27, except two turned maps at 0.42-0.43 that no figure here tells (a rival does)
    "height_misfit": (0.75, 1.1),
    # WKS is intrinsic, blind to turns and mirrors: right maps at most 0.36, deflated and unrelated 0.43-0.65
    "descriptor_misfit": (0.45, 1.0),
    # right maps of near-isometric bodies at most 0.34 (0.31 below error 5); the deflated failures and every
    # pair without correspondence 0.36-0.45 (a thin margin: see docs/benchmarks.md)
    "ortho_error": (0.35, 0.6),
    # right maps tear at fingers and toes only: at most 1.4% of the edge length; a limb torn off and swapped more
    "tear": (0.05, 0.15),
    # below 70% of the source covered, the map folds the target onto a part of it (right maps cover 99.7-100%)
    "coverage": (0.7, 0.5),
    # right maps 0.70-0.98; mirrored maps and the other failures -0.06-0.51, unrelated shapes -0.03-0.57
    "orientation": (0.6, 0.2),
    # share of the target's main area with confidence below 0.5: right maps at most 3.4%; a torn-off limb more
    "low_confidence_share": (0.1, 0.3),
}
_HIGHER_IS_BETTER = {"coverage", "orientation"}
# A map sent elsewhere on most of the surface (a body turned front to back) that the verification's heights
# left unsettled casts doubt unless the returned map beats it on each figure that can tell a turn: the fine
# heights (extrinsic), the wave kernel signature (intrinsic) and the orientation balance (a turn keeps
# orientation only roughly). Each alone is noisy; a right map beats a turned one on all three in most pairs.
COMPARED = ("height_misfit", "descriptor_misfit", "orientation")
_WORDS = {
    "height_misfit": "the map preserves local surface heights poorly (height misfit {v:.2f})",
    "descriptor_misfit": "the map preserves the wave kernel signature poorly (misfit {v:.2f})",
    "ortho_error": "the functional map is far from orthonormal (error {v:.2f}): the shapes are not near-isometric",
    "tear": "the map tears the surface apart ({p:.0f}% of the edge length torn)",
    "coverage": "the images cover only {p:.0f}% of the source surface",
    "orientation": "the map keeps left and right on too little of the surface (orientation balance {v:.2f}; a mirror is below 0)",
    "low_confidence_share": "{p:.0f}% of the target surface has low confidence",
}


def _main_surface(mesh: Mesh, mass) -> np.ndarray:
    """Vertices on the main parts.

    Connected by faces, with mass, in parts of at least MAIN_PART_SHARE of the largest part's mass.
    """
    n = mesh.n_vertices
    f = mesh.faces
    e = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    _, label = connected_components(sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)), directed=False)
    part_mass = np.bincount(label, mass, minlength=label.max() + 1)
    return (part_mass[label] >= MAIN_PART_SHARE * part_mass.max()) & (mass > 0)


def _robust_variance(F, w):
    """Weighted variance of each column after clipping it to its weighted 1st-99th percentiles.

    The clipping keeps a few wild vertices (fin tips, spikes) from setting the scale.
    """
    out = np.empty(F.shape[1])
    for c in range(F.shape[1]):
        o = np.argsort(F[:, c])
        cw = np.cumsum(w[o])
        lo, hi = F[o[np.searchsorted(cw, 0.01 * cw[-1])], c], F[o[min(np.searchsorted(cw, 0.99 * cw[-1]), len(o) - 1)], c]
        x = np.clip(F[:, c], lo, hi)
        out[c] = w @ (x - w @ x) ** 2
    return np.maximum(out, 1e-300)


def _function_misfit(Ft, Fs_pulled, w, variance):
    """Per-vertex squared misfit relative to each function's (robust) variance on the target, and its weighted mean.

    The misfit is averaged over the functions and clipped at MISFIT_CLIP; the mean is 0 for preserved
    functions, about 2 for unrelated ones.
    """
    per = np.minimum(((Ft - Fs_pulled) ** 2 / variance).mean(axis=1), MISFIT_CLIP)
    return per, float(w @ per)


def resolved_functions(n_vertices: int) -> int:
    """How many eigenfunctions a mesh of ``n_vertices`` resolves with SAMPLES_PER_WAVELENGTH edges per wavelength."""
    return int(n_vertices * (1.65 / SAMPLES_PER_WAVELENGTH) ** 2)


def height_radii(n_vertices: int) -> tuple:
    """The ball radii (of sqrt(area)) for meshes whose coarser main surface has ``n_vertices`` vertices.

    HEIGHT_RADII, each at least the radius of a ball that holds BALL_VERTICES vertices on average.
    """
    floor = float(np.sqrt(BALL_VERTICES / (np.pi * max(int(n_vertices), 1))))
    return tuple(max(r, floor) for r in HEIGHT_RADII)


def _heights(normals, basis: Basis, x, main, radii, seed: int = 0):
    """Heights in balls of ``radii`` on the main surface, about the ball's mean normal (noise tilts single normals)."""
    return ball_heights(x, normals, basis, main, radii, HEIGHT_QUERIES, HEIGHT_PROBES, HEIGHT_K, seed, plane="ball")


def _smooth(values, basis: Basis, radius_sq_area: float):
    """Heat diffusion of vertex values for time t = r^2 A / 4 (spreads about r), in the basis."""
    return basis.diffused(values, radius_sq_area / 4.0)


def _orientation_balance(ys, xt, ns, nt, faces, keep):
    """Area-weighted share of image triangles keeping their side minus the share flipping it.

    ``ys`` and ``ns`` are the (smoothed) image points and source normals at each target vertex.
    """
    f = faces[keep[faces].all(axis=1)]
    if not len(f):
        return 0.0
    side_t = np.sign(np.einsum("ij,ij->i", np.cross(xt[f[:, 1]] - xt[f[:, 0]], xt[f[:, 2]] - xt[f[:, 0]]),
                               nt[f].sum(axis=1)))
    img = np.cross(ys[f[:, 1]] - ys[f[:, 0]], ys[f[:, 2]] - ys[f[:, 0]])
    side_s = np.sign(np.einsum("ij,ij->i", img, ns[f].sum(axis=1)))
    weight = np.linalg.norm(img, axis=1)
    total = weight.sum()
    return float((weight * side_t * side_s).sum() / total) if total > 0 else 0.0


def attach(match, source_mesh: Mesh, target_mesh: Mesh, orientation: str = "preserving", n_jobs: int = 1):
    """Set ``match.info["quality"]`` and ``match.confidence`` by :func:`assess`; the match is returned.

    A map is at best doubtful when the match left it a rival (``info["rival"]``, :meth:`Judge.rival`): a map
    that sends most of the surface elsewhere, is not failed by its own figures, and that it does not beat on
    every figure of COMPARED (:func:`beats`).
    """
    t = time.perf_counter()
    quality, match.confidence = assess(source_mesh, target_mesh, match.C, match.target_to_source,
                                       match.source_basis, match.target_basis, orientation, n_jobs)
    rival = match.info.get("rival")
    if rival:
        mine, its = rival["chosen_figures"], rival["figures"]
        level = ", ".join(f"{key.replace('_', ' ')} {its[key]:.2f} against {mine[key]:.2f}" for key in COMPARED
                          if not beats({key: mine[key]}, {key: its[key]}))
        quality["reasons"].append(f"another map that sends most of the surface elsewhere ({rival['start']}) is at "
                                  f"least as good by {level}: the body may be turned")
        if quality["verdict"] == "good":
            quality["verdict"] = "doubtful"
    match.info["quality"] = quality
    match.timings["quality"] = time.perf_counter() - t
    return match


def beats(figures, other) -> bool:
    """Whether ``figures`` dominate ``other`` on the figures of COMPARED that both have.

    At least as good on each and better on one (Pareto): a tie, as of two maps that both keep every side
    (orientation 1), tells neither way.
    """
    signed = [(1.0 if key in _HIGHER_IS_BETTER else -1.0) * (figures[key] - other[key])
              for key in COMPARED if key in figures and key in other]
    return all(d >= 0 for d in signed) and any(d > 0 for d in signed)


def assess(source_mesh: Mesh, target_mesh: Mesh, C, target_to_source, source_basis: Basis, target_basis: Basis,
           orientation: str = "preserving", n_jobs: int = 1):
    """(quality, confidence) of a map.

    ``quality`` = {"verdict", "reasons", figures...}, ``confidence``
    (n_target,) in [0, 1]. ``orientation`` as asked of the match: with "reversing" a mirrored map is the
    wanted one, with "any" orientation is not judged. ``n_jobs``: processes for the two meshes' functions.
    """
    judge = Judge(source_mesh, target_mesh, source_basis, target_basis, orientation, n_jobs)
    if judge.empty:
        return {"verdict": "failed", "reasons": ["no surface to judge the map on"]}, np.zeros(target_mesh.n_vertices)
    figures, local = judge.figures(C, target_to_source, local=True)
    confidence = judge.confidence(*local)
    figures["low_confidence_share"] = float(judge.wt @ (confidence < 0.5))
    figures["mean_confidence"] = float(judge.wt @ confidence)
    quality = verdict(figures)
    quality.update(figures)
    return quality, confidence


class Judge:
    """The figures of any map between one pair of meshes (see the module doc), per-mesh work done once.

    The per-mesh functions (wave kernel signatures, heights) are kept on the bases, so later judges of the
    same bases (several maps, a second assessment) reuse them.
    """

    def __init__(self, source_mesh: Mesh, target_mesh: Mesh, source_basis: Basis, target_basis: Basis,
                 orientation: str = "preserving", n_jobs: int = 1):
        self.target_mesh, self.target_basis, self.orientation = target_mesh, target_basis, orientation
        ms, mt = np.asarray(source_basis.mass, float), np.asarray(target_basis.mass, float)
        main_s, main_t = _main_surface(source_mesh, ms), _main_surface(target_mesh, mt)
        self.main_t = main_t
        self.empty = not main_t.any() or not main_s.any()
        if self.empty:
            return
        ws = np.where(main_s, ms, 0.0) / ms[main_s].sum()
        self.wt = np.where(main_t, mt, 0.0) / mt[main_t].sum()
        xs = source_mesh.vertices / np.sqrt(source_mesh.face_areas()[main_s[source_mesh.faces].all(axis=1)].sum())
        xt = target_mesh.vertices / np.sqrt(target_mesh.face_areas()[main_t[target_mesh.faces].all(axis=1)].sum())
        self.xs, self.xt = xs - (ws @ xs), xt - (self.wt @ xt)
        self.ns = vertex_normals(source_mesh.vertices, source_mesh.faces)
        self.nt = vertex_normals(target_mesh.vertices, target_mesh.faces)
        n_main = min(int(main_s.sum()), int(main_t.sum()))
        radii = height_radii(n_main)  # the same balls on both meshes
        k_wks = min(source_basis.k, target_basis.k, WKS_K, max(resolved_functions(n_main), 10))
        sides = [(source_basis, self.ns, self.xs, main_s), (target_basis, self.nt, self.xt, main_t)]
        key = ("quality", N_WKS, k_wks, radii)  # each basis's cache is its mesh's
        missing = [side for side in sides if key not in side[0]._cache]
        # Each mesh's functions are independent of the other's: with n_jobs=2, one process each.
        for side, functions in zip(missing, fork_map(lambda side: _mesh_functions(*side, k_wks, radii), missing, n_jobs),
                                   strict=True):
            side[0]._cache[key] = functions
        (self.Ds, self.Hs), (self.Dt, self.Ht) = (side[0]._cache[key] for side in sides)
        self.var_D, self.var_H = _robust_variance(self.Dt, self.wt), _robust_variance(self.Ht, self.wt)
        edges = target_mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)  # inner edges twice: shares unchanged
        self.edges = edges[main_t[edges].all(axis=1)]
        self.length_t = np.linalg.norm(self.xt[self.edges[:, 0]] - self.xt[self.edges[:, 1]], axis=1)
        on_s = np.flatnonzero(main_s)
        self.cover_points = np.random.default_rng(0).choice(on_s, min(N_COVER, len(on_s)), replace=False, p=ws[on_s])
        self.r2a = SMOOTH_RADIUS**2 * target_basis.area

    def figures(self, C, target_to_source, local: bool = False):
        """The figures of a map (all but the confidence's); with ``local``, also what :meth:`confidence` needs."""
        T = np.asarray(target_to_source, dtype=np.int64)
        xs, xt, wt = self.xs, self.xt, self.wt
        d_per, d_mean = _function_misfit(self.Dt, self.Ds[T], wt, self.var_D)
        h_mean = _function_misfit(self.Ht, self.Hs[T], wt, self.var_H)[1]
        # Tearing along the target's edges on the main surface.
        a, b = self.edges[:, 0], self.edges[:, 1]
        length_s = np.linalg.norm(xs[T[a]] - xs[T[b]], axis=1)
        torn = length_s > TEAR_RADIUS
        tear = float(self.length_t[torn].sum() / max(self.length_t.sum(), 1e-300))
        # Coverage of the source's main area by the images.
        images = xs[np.unique(T[self.main_t])]
        on_s = self.cover_points
        coverage = float(np.mean(np.linalg.norm(images[nearest_neighbors(xs[on_s], images, "brute")] - xs[on_s], axis=1)
                                 <= COVER_RADIUS))
        tb = self.target_basis
        ori = _orientation_balance(_smooth(xs[T], tb, self.r2a * ORIENT_SMOOTH), xt,
                                   _smooth(self.ns[T], tb, self.r2a * ORIENT_SMOOTH), self.nt, self.target_mesh.faces,
                                   self.main_t)
        if self.orientation == "reversing":
            ori = -ori
        elif self.orientation == "any":
            ori = abs(ori)
        sq = min(ORTHO_K, *np.shape(C))
        Cq = np.asarray(C, float)[:sq, :sq]
        ortho = float(np.linalg.norm(Cq.T @ Cq - np.eye(sq)) / np.sqrt(sq))
        figures = {"height_misfit": h_mean, "descriptor_misfit": d_mean, "ortho_error": ortho, "tear": tear,
                   "coverage": coverage, "orientation": ori}
        return (figures, (d_per, length_s, torn)) if local else figures

    def rival(self, chosen, alternatives):
        """The first of ``alternatives`` that :func:`verdict` does not fail and the ``chosen`` map does not beat, or None.

        Maps are (C, target_to_source), alternatives (name, C, target_to_source); the rival is returned as
        {"start": its name, "figures", "chosen_figures"} (the figures of COMPARED).
        """
        def compared(C, T):
            figures = self.figures(C, T)
            return figures, {key: figures[key] for key in COMPARED}

        mine = compared(*chosen)[1]
        for name, C, T in alternatives:
            figures, its = compared(C, T)
            # A map the verdict fails by its own figures (mirrored, torn, unrelated) is no alternative to weigh.
            if verdict(figures)["verdict"] != "failed" and not beats(mine, its):
                return {"start": name, "figures": its, "chosen_figures": mine}
        return None

    def confidence(self, d_per, length_s, torn) -> np.ndarray:
        """(n_target,) in [0, 1]: local badness (tearing, stretch, descriptor misfit), smoothed over SMOOTH_RADIUS."""
        main_t, tb, r2a = self.main_t, self.target_basis, self.r2a
        a, b = self.edges[:, 0], self.edges[:, 1]
        n = self.target_mesh.n_vertices
        around_t = np.bincount(a, self.length_t, n) + np.bincount(b, self.length_t, n)
        capped = np.minimum(length_s, TEAR_RADIUS)
        around_s = np.bincount(a, capped, n) + np.bincount(b, capped, n)
        torn_len = np.bincount(a, self.length_t * torn, n) + np.bincount(b, self.length_t * torn, n)
        inside = np.where(main_t, 1.0, 0.0)
        norm = np.maximum(_smooth(inside, tb, r2a), 1e-12)
        tear_loc = _smooth(np.where(main_t, torn_len / np.maximum(around_t, 1e-300), 0.0), tb, r2a) / norm
        stretch = np.maximum(_smooth(np.where(main_t, around_s, 0.0), tb, r2a), 1e-12) / np.maximum(
            _smooth(np.where(main_t, around_t, 0.0), tb, r2a), 1e-12)
        misfit_loc = _smooth(np.where(main_t, d_per, 0.0), tb, r2a) / norm
        bad = (TEAR_WEIGHT * np.clip(tear_loc, 0, None) + np.maximum(np.abs(np.log(stretch)) - np.log(STRETCH_FREE), 0.0)
               + np.clip(misfit_loc, 0, None) / MISFIT_SCALE)
        confidence = np.clip(np.exp(-bad), 0.0, 1.0)
        if not main_t.all():  # loose vertices, small parts: the confidence of the nearest main-surface vertex
            on = np.flatnonzero(main_t)
            confidence[~main_t] = confidence[on[nearest_neighbors(self.xt[~main_t], self.xt[on], "brute")]]
        return confidence


def _mesh_functions(basis: Basis, normals, x, main, k_wks, radii) -> tuple:
    """(wave kernel signature in the first k_wks eigenfunctions, heights) of one mesh: what the judge compares."""
    return wks(basis.truncate(k_wks), N_WKS), _heights(normals, basis, x, main, radii)


def verdict(figures) -> dict:
    """{"verdict", "reasons"} from the figures of :func:`assess` and THRESHOLDS.

    "failed" if any figure is past its failed bar, "doubtful" if any is past its doubtful bar, else "good".
    """
    level, reasons = 0, []
    for key, (doubt, fail) in THRESHOLDS.items():
        v = figures.get(key)
        if v is None:
            continue
        sign = -1.0 if key in _HIGHER_IS_BETTER else 1.0
        here = 2 if sign * v > sign * fail else 1 if sign * v > sign * doubt else 0
        if here:
            reasons.append(_WORDS[key].format(v=v, p=100 * v))
            level = max(level, here)
    return {"verdict": ("good", "doubtful", "failed")[level], "reasons": reasons}
