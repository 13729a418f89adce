"""Copy the demo's pictures into docs/images, small enough for the repository (PNG, 256 colours, at most
1200 px wide): ``coordinates.png`` (fmaps_core.render's Figure 7 picture) and ``demo.png`` (render_scene.py's
comparison with Data Transfer). Run after ``make demo``; the pictures come from the generated meshes only.

    python sample_scenes/docs_images.py [--demo demo_out] [--out docs/images]
"""

from __future__ import annotations

import argparse
import os

from PIL import Image

PICTURES = {"coordinates.png": "coordinates.png", "scene.png": "demo.png"}


def shrink(src, dst, width=1200):
    im = Image.open(src).convert("RGB")
    if im.width > width:
        im = im.resize((width, round(im.height * width / im.width)), Image.Resampling.LANCZOS)
    im.quantize(256, method=Image.Quantize.MEDIANCUT).save(dst, optimize=True)
    return os.path.getsize(dst)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demo", default="demo_out")
    ap.add_argument("--out", default=os.path.join("docs", "images"))
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    for name, target in PICTURES.items():
        dst = os.path.join(args.out, target)
        print(f"wrote {dst} ({shrink(os.path.join(args.demo, name), dst) // 1024} KB)")


if __name__ == "__main__":
    main()
