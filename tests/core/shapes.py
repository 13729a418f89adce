"""Generated test shapes (no files from disk) and known maps between them."""

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

import fmaps_core as fc

K = 40  # eigenfunctions used by most tests


def rotation(rotvec):
    """3x3 rotation matrix of a rotation vector."""
    return Rotation.from_rotvec(rotvec).as_matrix()


def icosphere(subdivisions, radius=1.0):
    """Trimesh icosphere as a Mesh."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return fc.Mesh(s.vertices, s.faces, name=f"icosphere{subdivisions}")


def sphere_and_small_part(subdivisions=(3, 2)):
    """A unit sphere with a sphere of radius 0.2 beside it: deflated by 0.3, the small part goes through itself."""
    big, small = icosphere(subdivisions[0]), icosphere(subdivisions[1], radius=0.2)
    return fc.Mesh(np.vstack([big.vertices, small.vertices + [3.0, 0.0, 0.0]]),
                   np.vstack([big.faces, small.faces + big.n_vertices]))


def grid(nx, ny, width, height):
    """Flat triangulated rectangle in the z=0 plane: (vertices, faces)."""
    x, y = np.meshgrid(np.linspace(0, width, nx), np.linspace(0, height, ny), indexing="ij")
    v = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return v, np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])


def tube(n_around=24, n_along=60, radius=0.3, length=3.0):
    """Open cylinder along z centred at the origin: (vertices, faces)."""
    th, z = np.meshgrid(np.linspace(0, 2 * np.pi, n_around, endpoint=False), np.linspace(-length / 2, length / 2, n_along))
    v = np.column_stack([radius * np.cos(th).ravel(), radius * np.sin(th).ravel(), z.ravel()])
    idx = np.arange(n_along * n_around).reshape(n_along, n_around)
    a, b = idx[:-1], np.roll(idx[:-1], -1, axis=1)
    c, d = np.roll(idx[1:], -1, axis=1), idx[1:]
    return v, np.vstack([np.column_stack([a.ravel(), b.ravel(), c.ravel()]), np.column_stack([a.ravel(), c.ravel(), d.ravel()])])


def bend_strip(v, radius):
    """Roll the x axis of a flat strip onto a cylinder of the given radius (an exact isometry)."""
    x = v[:, 0]
    return np.column_stack([radius * np.sin(x / radius), v[:, 1], radius * (1 - np.cos(x / radius))])


def bend_z(v, radius):
    """Bend the z axis into an arc of the given radius in the y-z plane (near-isometric when mild)."""
    x, y, z = v.T
    return np.column_stack([x, radius - (radius - y) * np.cos(z / radius), (radius - y) * np.sin(z / radius)])


def creature(symmetric, subdivisions=3):
    """Elongated bumpy sphere: mirror-symmetric in x only (symmetric=True) or without any symmetry."""
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(s.vertices)
    centers = [(0, 0.6, 0.8), (0, -0.7, -0.4), (0, 0, 1), (0, 0.5, -0.8), (0.7, 0.3, 0.2)]
    heights = [0.35, 0.25, 0.3, 0.2, 0.25 if symmetric else 0.3]
    if symmetric:
        centers.append((-0.7, 0.3, 0.2))
        heights.append(0.25)
    r = np.ones(len(v))
    for c, h in zip(centers, heights, strict=True):
        c = np.asarray(c, float) / np.linalg.norm(c)
        r += h * np.exp(-np.sum((v - c) ** 2, axis=1) / 0.16)
    name = "bilateral" if symmetric else "asymmetric"
    return fc.Mesh(v * r[:, None] * [0.7, 0.8, 1.5], s.faces, name=name)


def permuted(vertices, faces, perm, name):
    """Mesh whose vertex i is input vertex perm[i] (same surface, shuffled order)."""
    inverse = np.argsort(perm)
    return fc.Mesh(np.asarray(vertices)[perm], inverse[faces], name=name)


@dataclass
class KnownMap:
    """A source/target pair with the true target_to_source map (and its mirror image, if any)."""

    source: fc.Mesh
    target: fc.Mesh
    truth: np.ndarray
    mirror: np.ndarray
    geodesics: fc.HeatGeodesics

    def error(self, target_to_source, truth=None, every=3):
        """Mean normalised geodesic error against the truth (or another map), on every third target vertex."""
        truth = self.truth if truth is None else truth
        pick = slice(None, None, every)
        return float(fc.geodesic_errors(self.source, target_to_source[pick], truth[pick], geodesics=self.geodesics).mean())


def known_map(source, target_vertices, seed):
    """Target: a vertex-shuffled copy of source with moved vertices; true and mirror maps attached."""
    perm = np.random.default_rng(seed).permutation(source.n_vertices)
    target = permuted(target_vertices, source.faces, perm, name=f"{source.name}-target")
    mirror = cKDTree(source.vertices).query(source.vertices * [-1, 1, 1])[1]
    return KnownMap(source, target, perm, mirror[perm], fc.HeatGeodesics(source))


ARM_DIRECTIONS = np.array([(1, 0.2, 0), (-0.9, 0.3, 0.2), (0.1, -1, 0.3), (0.2, 0.4, 1), (-0.3, -0.2, -1), (0.3, 1, -0.4)])
ARM_DIRECTIONS = ARM_DIRECTIONS / np.linalg.norm(ARM_DIRECTIONS, axis=1)[:, None]
ARM_LENGTHS = (1.1, 0.9, 1.0, 0.8, 1.2, 0.7)


def protrusion_body(n_arms, sphere="ico3"):
    """Ellipsoidal body with n_arms (1..6) protrusions of different lengths, no symmetry.

    ``sphere`` is the tessellation: "ico3" (642 vertices), "ico4" (2562) or "uv" (a latitude-longitude
    sphere, 1682 vertices); the surface is the same (radius a function of the direction), so vertices
    of two tessellations correspond by direction (:func:`direction_map`).
    """
    s = trimesh.creation.uv_sphere(count=[30, 30]) if sphere == "uv" else trimesh.creation.icosphere(int(sphere[-1]))
    u = np.asarray(s.vertices) / np.linalg.norm(s.vertices, axis=1)[:, None]
    r = np.ones(len(u))
    for d, h in zip(ARM_DIRECTIONS[:n_arms], ARM_LENGTHS, strict=False):
        r += h * np.exp(-np.sum((u - d) ** 2, axis=1) / 0.06)
    return fc.Mesh(u * r[:, None] * [1.0, 0.9, 1.1], s.faces, name=f"body{n_arms}-{sphere}")


def body_directions(mesh):
    """Unit direction of each vertex of a protrusion_body (undoing its axis scaling and radius)."""
    w = mesh.vertices / [1.0, 0.9, 1.1]
    return w / np.linalg.norm(w, axis=1)[:, None]


def direction_map(mesh_a, mesh_b):
    """For each vertex of mesh_b, the vertex of mesh_a in the nearest direction (same protrusion_body)."""
    return cKDTree(body_directions(mesh_a)).query(body_directions(mesh_b))[1]
