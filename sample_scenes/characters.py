"""Generated characters with a skeleton: rest shapes of chosen proportions, skin weights from bone
segments, linear-blend-skinned poses and the true correspondence. Plain numpy (no Blender), reproducible.

Every character is a star-shaped surface r(p) over the unit sphere with bumps for head, arms, legs and a
nose (the nose tells front from back); proportions change the bumps and the body's scale. Two characters
sampled on different point sets correspond through the shared sphere parameter, so the true map is known
whatever the proportions, pose and vertex count.
"""

from __future__ import annotations

import numpy as np
from make_pair import sphere_mesh
from scipy.spatial import cKDTree

# Blender's convention: the character faces -Y, its left (.L) is +X, up is +Z.
_PARTS = {  # bump direction on the sphere
    "head": (0.0, 0.0, 1.0),
    "arm.L": (1.0, 0.0, 0.25),
    "arm.R": (-1.0, 0.0, 0.25),
    "leg.L": (0.5, 0.0, -1.0),
    "leg.R": (-0.5, 0.0, -1.0),
    "nose": (0.0, -1.0, 0.55),
    "belly": (0.0, -1.0, -0.1),
}

PROPORTIONS = {
    # bump (height, width) per part and the body's (x, y, z) scale
    "stocky": {"head": (0.55, 0.33), "arm.L": (0.75, 0.22), "arm.R": (0.75, 0.22), "leg.L": (0.6, 0.25),
               "leg.R": (0.6, 0.25), "nose": (0.3, 0.15), "belly": (0.3, 0.45), "scale": (0.75, 0.55, 1.2)},
    "lanky": {"head": (0.5, 0.31), "arm.L": (0.85, 0.21), "arm.R": (0.85, 0.21), "leg.L": (0.68, 0.24),
              "leg.R": (0.68, 0.24), "nose": (0.32, 0.15), "belly": (0.25, 0.45), "scale": (0.7, 0.52, 1.3)},
}

BONES = ("spine", "head", "arm.L", "arm.R", "leg.L", "leg.R")
_PARENT = {"spine": None, "head": "spine", "arm.L": "spine", "arm.R": "spine", "leg.L": None, "leg.R": None}


def _unit(d):
    d = np.asarray(d, float)
    return d / np.linalg.norm(d)


def surface(params, proportions):
    """Rest-pose surface points for sphere parameters (n, 3)."""
    r = np.ones(len(params))
    for part, d in _PARTS.items():
        h, w = proportions[part]
        r += h * np.exp(-(1 - params @ _unit(d)) / (w * w))
    return params * r[:, None] * np.asarray(proportions["scale"])


def bones(proportions):
    """Rest bone segments {name: (head, tail)} inside the body: spine up the middle, limbs to their tips."""
    tip = {p: surface(_unit(d)[None], proportions)[0] for p, d in _PARTS.items()}
    sz = proportions["scale"][2]
    hip, chest = np.array([0.0, 0.0, -0.25 * sz]), np.array([0.0, 0.0, 0.45 * sz])
    out = {"spine": (hip, chest), "head": (chest, 0.85 * tip["head"])}
    for side in ("L", "R"):
        arm = tip[f"arm.{side}"]
        out[f"arm.{side}"] = (np.array([0.35 * arm[0], 0.0, chest[2] * 0.8]), 0.85 * arm)
        leg = tip[f"leg.{side}"]
        out[f"leg.{side}"] = (np.array([0.4 * leg[0], 0.0, hip[2]]), 0.85 * leg)
    return out


def _segment_distance(x, a, b):
    ab = b - a
    t = np.clip(((x - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(x - (a + t[:, None] * ab), axis=1)


def skin_weights(vertices, bone_segments, falloff: float = 0.05, max_influences: int = 4):
    """Automatic-style skin weights (n, n_bones): softmax of minus the distance to each bone segment over
    ``falloff`` (a fraction of the height), largest ``max_influences`` kept, rows summing to 1."""
    x = np.asarray(vertices, float)
    height = np.ptp(x[:, 2])
    d = np.column_stack([_segment_distance(x, *bone_segments[b]) for b in BONES])
    w = np.exp(-(d - d.min(axis=1, keepdims=True)) / (falloff * height))
    w[w < 1e-3] = 0.0
    if max_influences < w.shape[1]:
        np.put_along_axis(w, np.argsort(-w, axis=1)[:, max_influences:], 0.0, axis=1)
    return w / w.sum(axis=1, keepdims=True)


def _rotation(axis, degrees):
    axis = _unit(axis)
    a = np.radians(degrees)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


# Poses are skinned with broader weights than the stored skin weights (POSE_FALLOFF): sharp blending
# creases the surface at the joints, which is no longer near-isometric. At these angles (arms up to 37
# degrees) the generated pairs stay near-isometric enough for functional maps; at twice them not.
# The posing weights keep every bone: cutting them to the strongest four (as the stored weights are)
# makes them jump where the fourth and fifth bone swap, and the posed surface tore along those lines
# (edges stretched 4.5x, folds of 176 degrees across the chest of the "wave" pose).
POSE_FALLOFF = 0.2
POSES = {  # bone: (axis, degrees), rotations about each bone's head, children follow their parent
    "rest": {},
    "wave": {"spine": ((1, 0, 0), 9), "head": ((0, 0, 1), 18), "arm.L": ((0, 1, 0), -37),
             "arm.R": ((0, 1, 0), -27), "leg.L": ((1, 0, 0), -18), "leg.R": ((0, 1, 0), -8)},
    "crouch": {"spine": ((1, 0, 0), -15), "head": ((1, 0, 0), 12), "arm.L": ((0, 0, 1), 30),
               "arm.R": ((0, 1, 0), 33), "leg.L": ((0, 1, 0), 15), "leg.R": ((1, 0, 0), 22)},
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
    x = np.asarray(vertices, float)
    out = np.zeros_like(x)
    for j, (R, t) in enumerate(bone_transforms(bone_segments, pose)[b] for b in BONES):
        out += w[:, j : j + 1] * (x @ R.T + t)
    return out


def make_character(n_vertices, proportions="stocky", pose="rest", seed=1):
    """(posed vertices, faces, sphere parameters, rest bones, skin weights) of one character."""
    props = PROPORTIONS[proportions]
    params, faces = sphere_mesh(n_vertices, seed=seed)
    rest = surface(params, props)
    segs = bones(props)
    w = skin_weights(rest, segs)
    posing = skin_weights(rest, segs, falloff=POSE_FALLOFF, max_influences=len(BONES))
    posed = pose_vertices(rest, posing, segs, POSES[pose])
    return posed, faces, params, segs, w


def true_map(target_params, source_params):
    """target -> source vertex with the nearest sphere parameter (the same point of the character)."""
    return cKDTree(source_params).query(target_params)[1]
