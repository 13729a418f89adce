"""Pictures like the paper's figures: functions as vertex colours, C as a heat map (needs matplotlib).

``python -m fmaps_core.render SOURCE TARGET MATCH.npz --out DIR`` writes ``coordinates.png`` (source
XYZ as colours, their image on the target through C alone and through the point map) and
``fmap.png`` (|C|).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from .errors import FmapsError
from .maps.transfer import coordinate_colors


def _plt():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.collections import PolyCollection
    except ImportError:
        raise FmapsError("rendering needs matplotlib: pip install 'fmaps[demo]'") from None
    return plt, PolyCollection


def draw_mesh(ax, vertices, faces, colors, view=(0.0, 0.0)):
    """Flat-shaded orthographic view, faces sorted back to front (painter's algorithm)."""
    _, PolyCollection = _plt()
    az, el = np.radians(view)
    rot_z = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    rot_x = np.array([[1, 0, 0], [0, np.cos(el), -np.sin(el)], [0, np.sin(el), np.cos(el)]])
    v = (np.asarray(vertices) - np.mean(vertices, axis=0)) @ (rot_x @ rot_z).T
    # screen: x right, z up; depth along y
    tri = v[faces]
    depth = tri[:, :, 1].mean(axis=1)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    shade = 0.35 + 0.65 * np.abs(n[:, 1])
    fc = np.clip(np.asarray(colors)[faces].mean(axis=1) * shade[:, None], 0, 1)
    order = np.argsort(-depth)
    ax.add_collection(PolyCollection(tri[order][:, :, [0, 2]], facecolors=fc[order], edgecolors="none"))
    ax.set_xlim(v[:, 0].min(), v[:, 0].max())
    ax.set_ylim(v[:, 2].min(), v[:, 2].max())
    ax.set_aspect("equal")
    ax.axis("off")


def draw_fmap(ax, C, title=None):
    """|C| as a heat map on [0, 1] (the paper's Figure 4); returns the image for a colour bar."""
    C = np.asarray(C)
    im = ax.imshow(np.abs(C), cmap="viridis", vmin=0, vmax=1)
    ax.set_title(f"|C|, {C.shape[0]} x {C.shape[1]}" if title is None else title)
    ax.set_xlabel("source eigenfunction")
    ax.set_ylabel("target eigenfunction")
    return im


def render_match(source, target, result, out_dir):
    """Write coordinates.png and fmap.png for a Match between two Meshes."""
    plt, _ = _plt()
    os.makedirs(out_dir, exist_ok=True)
    colors = coordinate_colors(source.vertices)
    panels = [("source: XYZ as colour", source, colors)]
    if result.source_basis is not None:
        panels.append(("target: through C only", target, np.clip(result.transfer(colors), 0, 1)))
    panels.append(("target: through the point map", target, colors[result.target_to_source]))
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 5))
    for ax, (title, mesh, col) in zip(np.atleast_1d(axes), panels, strict=True):
        draw_mesh(ax, mesh.vertices, mesh.faces, col, view=(20, 10))
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "coordinates.png"), dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 4.5))
    fig.colorbar(draw_fmap(ax, result.C), ax=ax)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "fmap.png"), dpi=110)
    plt.close(fig)


def main(argv=None):
    """``python -m fmaps_core.render``: draw a saved match's pictures into ``--out``; the exit status (2 for an error)."""
    import sys

    from .geometry.mesh import Mesh
    from .matching.result import Match

    ap = argparse.ArgumentParser(prog="python -m fmaps_core.render", description=__doc__.splitlines()[0])
    ap.add_argument("source")
    ap.add_argument("target")
    ap.add_argument("match")
    ap.add_argument("--out", default=".")
    args = ap.parse_args(argv)
    try:
        source, target = Mesh.load(args.source), Mesh.load(args.target)
        result = Match.load(args.match)
        # The npz holds no bases; rebuild the ones C lives in (deterministic; main parts or proxies where
        # the match used them).
        result.rebuild_bases(source, target)
        render_match(source, target, result, args.out)
    except FmapsError as exc:
        print(f"fmaps render: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}/coordinates.png and {args.out}/fmap.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
