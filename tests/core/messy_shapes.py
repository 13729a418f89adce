"""Generated real-world-style meshes: slivers, zero-area faces, seams, fins, characters with separate parts."""

import numpy as np
import trimesh
from shapes import bend_z, creature, permuted, rotation

import fmaps_core as fc


def sphere_band_evals(n):
    """Eigenvalues l(l+1) of the unit sphere with multiplicities 2l+1, the first n."""
    return np.array([deg * (deg + 1) for deg in range(20) for _ in range(2 * deg + 1)][:n], float)


def sliver_sphere(subdivisions=2, share=1.0, offset=1e-6, on_chord=False, seed=0):
    """Unit icosphere where a share of the faces is split at a point next to one edge.

    Each split face gives a sliver with an angle near 180 degrees (negative cotangent weight). With
    ``on_chord`` the point lies exactly on the edge, so the sliver has zero area: dropping it (what a
    cotangent Laplacian must do) leaves a slit.
    """
    s = trimesh.creation.icosphere(subdivisions)
    v, faces = [*s.vertices], []
    rng = np.random.default_rng(seed)
    for a, b, c in s.faces:
        if rng.random() >= share:
            faces.append((a, b, c))
            continue
        w = 0.2 + 0.6 * rng.random()
        p = (1 - w) * s.vertices[a] + w * s.vertices[b]  # on edge ab
        if not on_chord:
            p = p + offset * (s.vertices[c] - p)  # just inside the face, in its plane
        v.append(p)
        i = len(v) - 1
        faces += [(a, b, i), (b, c, i), (c, a, i)]
    return fc.Mesh(np.array(v), np.array(faces), name="sliver-sphere")


def seam_split(mesh, axis=0):
    """The same surface with the vertices of faces on one side of a plane duplicated (a UV seam)."""
    v = mesh.vertices
    f = mesh.faces.copy()
    side = v[f].mean(axis=1)[:, axis] > 0
    touched = np.unique(f[side])
    copy = np.arange(len(v))
    copy[touched] = len(v) + np.arange(len(touched))
    f[side] = copy[f[side]]
    return fc.Mesh(np.vstack([v, v[touched]]), f, name=f"{mesh.name}-seams"), touched


def fin():
    """Three square sheets sharing one edge (a non-manifold 'book'), plus a duplicated face."""
    v = [(0, 0, 0), (0, 0, 1)]
    faces = []
    for angle in (0.0, 2.0, 4.0):
        d = np.array([np.cos(angle), np.sin(angle), 0.0])
        base = len(v)
        v += [tuple(d), tuple(d + (0, 0, 1))]
        faces += [(0, base, base + 1), (0, base + 1, 1)]
    faces.append(faces[0])
    return fc.Mesh(np.array(v, float), np.array(faces), name="fin")


def ball(centre, radius, subdivisions=1):
    s = trimesh.creation.icosphere(subdivisions, radius=radius)
    return np.asarray(s.vertices) + centre, np.asarray(s.faces)


def character(eyes=True, nails=3, extra=(), symmetric=False):
    """Bumpy body (642 vertices) with small separate parts sitting on it: 'eyes' (42 vertices each) and
    'nails' (12 each). ``extra`` adds (vertices, faces) parts. Returns (mesh, part label per vertex)."""
    body = creature(symmetric=symmetric)
    bv = body.vertices
    parts = [(bv, body.faces)]
    sites = ([(10, 0.12, 1), (200, 0.12, 1)] if eyes else []) + [(400 + 60 * i, 0.06, 0) for i in range(nails)]
    for vid, r, sub in sites:
        p = bv[vid]
        parts.append(ball(p + p / np.linalg.norm(p) * r * 0.5, r, sub))
    parts += list(extra)
    v, f, label, off = [], [], [], 0
    for i, (pv, pf) in enumerate(parts):
        v.append(pv)
        f.append(np.asarray(pf) + off)
        label.append(np.full(len(pv), i))
        off += len(pv)
    return fc.Mesh(np.vstack(v), np.vstack(f), name="character"), np.concatenate(label)


def posed(mesh, seed=1, name="posed"):
    """Bent, rotated, moved and vertex-shuffled copy: (mesh, true target_to_source)."""
    perm = np.random.default_rng(seed).permutation(mesh.n_vertices)
    v = bend_z(mesh.vertices, 3.0) @ rotation([0.3, 0.6, 0.9]).T + [0.3, -1.0, 2.0]
    return permuted(v, mesh.faces, perm, name), perm
