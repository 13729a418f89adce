"""Stage 2 of the direct pipeline: the candidate starts, functional maps solved from several initialisations.

One unlucky initialisation must not decide the result: the energy is solved for both orientations at
every k_init, again with the first eigenfunctions pinned to the coarse sign-flip maps, and again with the
coordinates of the best rigid alignments as extra corresponding functions.
"""

from __future__ import annotations

import itertools

import numpy as np

from ..geometry.align import rigid_alignments, unit_rms
from ..geometry.mesh import Mesh
from ..maps.solve import solve_energy
from ..spectral.operators import normalize_operators
from .options import MatchOptions
from .sides import Sides

__all__ = ["WANTED", "candidate_starts", "sample_vertices", "sign_candidates"]

WANTED = {"preserving": 1.0, "reversing": -1.0, "any": 0.0}  # orientation -> the sign of the wanted map


def sign_candidates(A, B, n_modes: int, n_keep: int) -> list:
    """Diagonal maps diag(1, s) over the first eigenfunctions, best ``n_keep`` by descriptor fit.

    Between near-isometric shapes the first eigenfunctions map to themselves up to sign (their
    eigenvalues are well apart), so these 2^(n_modes-1) maps cover the coarse solutions, the mirror
    one included. Descriptor fit cannot tell a map from its mirror; the orientation score does later.
    """
    out = []
    for signs in itertools.product((1.0, -1.0), repeat=n_modes - 1):
        c = np.array((1.0,) + signs)
        out.append((float(np.sum((c[:, None] * A[:n_modes] - B[:n_modes]) ** 2)), np.diag(c)))
    out.sort(key=lambda x: x[0])
    return [C for _, C in out[:n_keep]]


def sample_vertices(bs, bt) -> tuple:
    """(source, target) sorted samples of at most 1000 vertices each, the same on every run.

    The rigid alignments and the candidate scores are computed on them.
    """
    rng = np.random.default_rng(1)
    ss = np.sort(rng.choice(bs.n_vertices, min(bs.n_vertices, 1000), replace=False))
    st = np.sort(rng.choice(bt.n_vertices, min(bt.n_vertices, 1000), replace=False))
    return ss, st


def candidate_starts(src: Mesh, tgt: Mesh, sides: Sides, options: MatchOptions, samples) -> list:
    """[(label, C0)]: energy solves (§5.2-5.3) at each k_init and orientation, sign-flip and rigid-alignment starts.

    C0 is of shape (k_init, k_init) or (k_top, k_top) (target x source).
    """
    e, c = options.energy, options.candidates
    bs, bt, A, B, k_top = sides.bs, sides.bt, sides.A, sides.B, sides.k_top
    wanted = WANTED[options.orientation]
    # k -> the descriptor orientation operators in the first k eigenfunctions, normalised
    orient = {ki: (normalize_operators(sides.orient_s[:, :ki, :ki]), normalize_operators(sides.orient_t[:, :ki, :ki]))
              for ki in sides.k_inits}

    def solve(A_, B_, ki, sign):
        """The energy with constraint functions A_ -> B_ (rows: the first ki eigenfunctions)."""
        return solve_energy(
            A_, B_, bs.evals[:ki], bt.evals[:ki],
            dcomm_source=sides.dcomm_s[:, :ki, :ki], dcomm_target=sides.dcomm_t[:, :ki, :ki],
            orient_source=orient[ki][0], orient_target=orient[ki][1],
            w_descr=e.w_descr, w_lap=e.w_lap, w_dcomm=e.w_dcomm,
            w_orient=e.w_orient if sign != 0 else 0.0, orient_sign=sign if sign != 0 else 1.0,
        )

    starts = []
    for ki in sides.k_inits:
        for sign in ([1.0, -1.0] if wanted != 0 else [0.0]):
            starts.append((f"energy solve k={ki}" + (f", orientation {sign:+.0f}" if sign else ""),
                           solve(A[:ki], B[:ki], ki, sign)))
    if c.sign_modes and c.sign_candidates:
        # Sign-flip starts: the energy solved again with the first eigenfunctions pinned to +-themselves
        # (extra constraint pairs w_pin e_i -> w_pin s_i e_i), so that the descriptors, the extrinsic ones
        # among them, decide the rest of the map instead of the refinement alone: what tells a body's
        # front from its back is beyond the first eigenfunctions.
        signs = sign_candidates(A, B, min(c.sign_modes, k_top), c.sign_candidates)
        if c.w_pin > 0 and signs:
            E = np.zeros((k_top, len(signs[0])))
            E[np.arange(E.shape[1]), np.arange(E.shape[1])] = c.w_pin
            signs = solve(np.hstack([A, E]), np.stack([np.hstack([B, E @ D]) for D in signs]), k_top, wanted)
        for i, C0 in enumerate(signs):
            starts.append((f"sign-flip start {i}", C0))
    if c.rigid_starts:
        # Extrinsic starts: the best rigid alignments of the two shapes (align.py); the aligned vertex
        # coordinates join the descriptors as three more corresponding functions, and the energy is
        # solved again: the rest of the map stays intrinsic, the coordinates pick the side.
        # Centred, and scaled together (not axis by axis, which would depend on how the shape is turned)
        # to the descriptors' unit norm per function on average (the unit-area mass sums to 1).
        ss, st = samples
        xs_u, xt_u = np.sqrt(3.0) * unit_rms(src.vertices, bs.mass), np.sqrt(3.0) * unit_rms(tgt.vertices, bt.mass)
        Bc = c.w_coords * bt.project(xt_u, k_top)
        for i, (_, R) in enumerate(rigid_alignments(xs_u[ss], xt_u[st], bs.mass[ss], bt.mass[st],
                                                    handedness=int(wanted), n_keep=c.rigid_starts)):
            Ac = c.w_coords * bs.project(xs_u @ R.T, k_top)
            starts.append((f"rigid alignment {i}", solve(np.hstack([A, Ac]), np.hstack([B, Bc]), k_top, wanted)))
    return starts
