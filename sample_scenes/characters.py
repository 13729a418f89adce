"""Generated characters with a skeleton: rest shapes of chosen proportions, skin weights from bone
segments, linear-blend-skinned poses and the true correspondence. Plain numpy (no Blender), reproducible.

Every character starts as a star-shaped surface r(p) over the unit sphere with bumps for the head, arms,
legs and a nose (the nose tells front from back). The bumps are then shaped into a body by a smooth
skinned deformation of their own: each limb is turned about its joint (legs straight down, arms in an
A-pose) and stretched along its bone, the torso scaled, by the proportions' lengths and widths. The
result reads as a figure: head, torso, two arms, two legs. Two characters sampled on different point
sets correspond through the shared sphere parameter, so the true map is known whatever the proportions,
pose and vertex count.
"""

from __future__ import annotations

import numpy as np
from make_pair import sphere_mesh
from scipy.spatial import cKDTree

# Blender's convention: the character faces -Y, its left (.L) is +X, up is +Z.
_PARTS = {  # bump direction on the sphere
    "head": (0.0, 0.0, 1.0),
    "arm.L": (1.0, 0.0, 0.3),
    "arm.R": (-1.0, 0.0, 0.3),
    "leg.L": (0.62, 0.0, -1.0),
    "leg.R": (-0.62, 0.0, -1.0),
    "nose": (0.0, -0.45, 1.0),
    "belly": (0.0, -1.0, -0.1),
}
_BUMPS = {  # bump (height, width) per part
    "head": (0.95, 0.36), "arm.L": (1.1, 0.21), "arm.R": (1.1, 0.21), "leg.L": (0.95, 0.23),
    "leg.R": (0.95, 0.23), "nose": (0.3, 0.13), "belly": (0.4, 0.45),
}
# Limb directions after shaping, and the shaping itself per proportions: torso (x, y, z) scale, head size,
# arm and leg stretch along their bones (1: as the bump), limb thickness across them.
_LIMB_DIRECTIONS = {"arm.L": (1.0, 0.0, -0.6), "arm.R": (-1.0, 0.0, -0.6), "leg.L": (0.22, 0.0, -1.0),
                    "leg.R": (-0.22, 0.0, -1.0)}
PROPORTIONS = {
    "average": {"torso": (0.6, 0.4, 0.95), "head": 1.0, "arms": 1.6, "legs": 1.9, "thickness": 0.85},
    "stocky": {"torso": (0.7, 0.5, 0.9), "head": 1.05, "arms": 1.45, "legs": 1.6, "thickness": 1.0},
    "lanky": {"torso": (0.54, 0.36, 1.05), "head": 0.95, "arms": 1.8, "legs": 2.15, "thickness": 0.78},
}

BONES = ("spine", "head", "arm.L", "arm.R", "leg.L", "leg.R")
_PARENT = {"spine": None, "head": "spine", "arm.L": "spine", "arm.R": "spine", "leg.L": None, "leg.R": None}


def _unit(d):
    d = np.asarray(d, float)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _bump_surface(params, torso):
    r = np.ones(len(params))
    for part, d in _PARTS.items():
        h, w = _BUMPS[part]
        r += h * np.exp(-(1 - params @ _unit(d)) / (w * w))
    return params * r[:, None] * np.asarray(torso)


def _segments(tip, torso_z):
    """Bone segments {name: (head, tail)} from the bump tips: spine up the middle, limbs to their tips."""
    hip, chest = np.array([0.0, 0.0, -0.3 * torso_z]), np.array([0.0, 0.0, 0.5 * torso_z])
    out = {"spine": (hip, chest), "head": (chest, 0.85 * tip["head"])}
    for side in ("L", "R"):
        arm = tip[f"arm.{side}"]
        out[f"arm.{side}"] = (np.array([0.45 * arm[0], 0.0, chest[2] * 0.75]), 0.88 * arm)
        leg = tip[f"leg.{side}"]
        out[f"leg.{side}"] = (np.array([0.45 * leg[0], 0.0, hip[2]]), 0.88 * leg)
    return out


def _rotation_between(a, b):
    a, b = _unit(a), _unit(b)
    v, c = np.cross(a, b), float(a @ b)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def _shaping(segs, proportions):
    """Affine (A, t) per bone, x -> A x + t: limbs turned to their directions and stretched along their bone
    (thickness across it) about the joint; the head scaled about the neck."""
    out = {"spine": (np.eye(3), np.zeros(3))}
    for b in BONES[1:]:
        head, tail = segs[b]
        a = _unit(tail - head)
        if b == "head":
            s_along = s_across = proportions["head"]
            R = np.eye(3)
        else:
            s_along = proportions["arms" if b.startswith("arm") else "legs"]
            s_across = proportions["thickness"]
            R = _rotation_between(a, _LIMB_DIRECTIONS[b])
        S = s_across * np.eye(3) + (s_along - s_across) * np.outer(a, a)
        A = R @ S
        out[b] = (A, head - A @ head)
    return out


def _blend(x, w, transforms):
    out = np.zeros_like(x)
    for j, b in enumerate(BONES):
        A, t = transforms[b]
        out += w[:, j : j + 1] * (x @ A.T + t)
    return out


def _segment_distance(x, a, b):
    ab = b - a
    t = np.clip(((x - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(x - (a + t[:, None] * ab), axis=1)


def skin_weights(vertices, bone_segments, falloff: float = 0.05, max_influences: int = 4, height=None):
    """Automatic-style skin weights (n, n_bones): softmax of minus the distance to each bone segment over
    ``falloff`` (a fraction of the height, by default the vertices'), largest ``max_influences`` kept, rows
    summing to 1."""
    x = np.asarray(vertices, float)
    height = np.ptp(x[:, 2]) if height is None else height
    d = np.column_stack([_segment_distance(x, *bone_segments[b]) for b in BONES])
    w = np.exp(-(d - d.min(axis=1, keepdims=True)) / (falloff * height))
    w[w < 1e-3] = 0.0
    if max_influences < w.shape[1]:
        np.put_along_axis(w, np.argsort(-w, axis=1)[:, max_influences:], 0.0, axis=1)
    return w / w.sum(axis=1, keepdims=True)


# The shaping blends with broad weights (SHAPE_FALLOFF, every bone kept): it must bend and stretch the
# bumps smoothly, never crease them.
SHAPE_FALLOFF = 0.12
HEAD_BULGE = 0.7


def _rest(params, proportions):
    torso = proportions["torso"]
    base = _bump_surface(params, torso)
    tip = {p: _bump_surface(_unit(d)[None], torso)[0] for p, d in _PARTS.items()}
    segs = _segments(tip, torso[2])
    # The height from the bump tips, not from the vertices: the shape is one function of the sphere parameter
    # whatever the sampling (and bones() needs no vertices).
    height = tip["head"][2] - tip["leg.L"][2]
    w = skin_weights(base, segs, falloff=SHAPE_FALLOFF, max_influences=len(BONES), height=height)
    shaping = _shaping(segs, proportions)
    rest = _blend(base, w, shaping)
    bones = {b: (h, shaping[b][0] @ t + shaping[b][1]) for b, (h, t) in segs.items()}
    # The head: a smooth bulge across the head bone near its top, over a narrower neck. The map
    # (t, r) -> (t, r f(t)) along the bone, with f > 0 smooth, is one-to-one: it cannot tear or fold.
    neck, top = bones["head"]
    axis = _unit(top - neck)
    length = np.linalg.norm(top - neck)
    t = (rest - neck) @ axis
    f = 1 + HEAD_BULGE * proportions["head"] * np.exp(-(((t - 0.75 * length) / (0.25 * length)) ** 2))
    rest = neck + t[:, None] * axis + ((rest - neck) - t[:, None] * axis) * f[:, None]
    return rest, bones


def surface(params, proportions):
    """Rest-pose surface points for sphere parameters (n, 3)."""
    return _rest(params, proportions)[0]


def bones(proportions):
    """Rest bone segments {name: (head, tail)} inside the body: spine up the middle, limbs to their tips."""
    return _rest(np.zeros((0, 3)), proportions)[1]


def _rotation(axis, degrees):
    axis = _unit(axis)
    a = np.radians(degrees)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


# Poses are skinned with broader weights than the stored skin weights (POSE_FALLOFF): sharp blending
# creases the surface at the joints, which is no longer near-isometric. The posing weights keep every
# bone: cutting them to the strongest four (as the stored weights are) makes them jump where the fourth
# and fifth bone swap, and the posed surface tore along those lines (edges stretched 4.5x, folds of
# 176 degrees across the chest of an earlier "wave" pose).
POSE_FALLOFF = 0.12
POSES = {  # bone: (axis, degrees), rotations about each bone's head, children follow their parent
    "rest": {},
    # right arm (-X) raised to wave, left arm down, head turned, one leg forward
    "wave": {"spine": ((0, 1, 0), 5), "head": ((0, 0, 1), 20), "arm.R": ((0, 1, 0), 55),
             "arm.L": ((0, 1, 0), 15), "leg.L": ((1, 0, 0), 18), "leg.R": ((1, 0, 0), -10)},
    # a stride: leaning forward, arms swinging, legs apart front to back
    "crouch": {"spine": ((1, 0, 0), -12), "head": ((1, 0, 0), 10), "arm.L": ((1, 0, 0), 30),
               "arm.R": ((1, 0, 0), -30), "leg.L": ((1, 0, 0), 25), "leg.R": ((1, 0, 0), -20)},
}


def bone_transforms(bone_segments, pose):
    """World (R, t) per bone for a pose: x -> R x + t, composed with the parent's transform."""
    out = {}
    for b in BONES:  # parents come first in BONES
        axis, deg = pose.get(b, ((1, 0, 0), 0.0))
        R = _rotation(axis, deg)
        head = bone_segments[b][0]
        t = head - R @ head
        parent = _PARENT[b]
        if parent is not None:
            Rp, tp = out[parent]
            R, t = Rp @ R, Rp @ t + tp
        out[b] = (R, t)
    return out


def pose_vertices(vertices, w, bone_segments, pose):
    """Linear blend skinning of rest vertices with weights w (n, n_bones)."""
    return _blend(np.asarray(vertices, float), w, bone_transforms(bone_segments, pose))


def make_character(n_vertices, proportions="stocky", pose="rest", seed=1):
    """(posed vertices, faces, sphere parameters, rest bones, skin weights) of one character."""
    props = PROPORTIONS[proportions]
    params, faces = sphere_mesh(n_vertices, seed=seed)
    rest, segs = _rest(params, props)
    w = skin_weights(rest, segs)
    posing = skin_weights(rest, segs, falloff=POSE_FALLOFF, max_influences=len(BONES))
    posed = pose_vertices(rest, posing, segs, POSES[pose])
    return posed, faces, params, segs, w


def true_map(target_params, source_params):
    """target -> source vertex with the nearest sphere parameter (the same point of the character)."""
    return cKDTree(source_params).query(target_params)[1]
