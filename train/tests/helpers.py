"""Tiny synthetic datasets in the `ibvsd dataset generate` format."""

from __future__ import annotations

import os

import numpy as np
from PIL import Image, ImageDraw

H, W = 180, 320


def random_quad(rng) -> np.ndarray:
    """A convex quad (relative coords) in TL,TR,BR,BL order, inside the image."""
    cx, cy = rng.uniform(0.35, 0.65), rng.uniform(0.35, 0.65)
    sx, sy = rng.uniform(0.12, 0.25), rng.uniform(0.15, 0.3)
    pts = np.array([[cx - sx, cy - sy], [cx + sx, cy - sy], [cx + sx, cy + sy], [cx - sx, cy + sy]])
    pts += rng.uniform(-0.03, 0.03, size=pts.shape)
    return pts.astype(np.float32)


def make_dataset(root: str, n: int = 24, seed: int = 0, folds: int = 7) -> str:
    rng = np.random.default_rng(seed)
    os.makedirs(os.path.join(root, "images"), exist_ok=True)
    os.makedirs(os.path.join(root, "splits"), exist_ok=True)
    rows, files = [], []
    for i in range(n):
        q = random_quad(rng)
        bg = tuple(int(v) for v in rng.integers(30, 110, 3))
        im = Image.new("RGB", (W, H), bg)
        ImageDraw.Draw(im).polygon([(x * W, y * H) for x, y in q], fill=(220, 210, 190))
        f = f"images/{i:05d}.png"
        im.save(os.path.join(root, f))
        files.append(f)
        rows.append(f + "," + ",".join(f"{v:.6f}" for v in q.reshape(-1)))
    with open(os.path.join(root, "labels.csv"), "w") as fh:
        fh.write("file,x1,y1,x2,y2,x3,y3,x4,y4\n" + "\n".join(rows) + "\n")
    with open(os.path.join(root, "frames.csv"), "w") as fh:
        fh.write("file,trajectory\n" + "\n".join(f"{f},{i}" for i, f in enumerate(files)) + "\n")
    nt = max(1, n // 6)
    with open(os.path.join(root, "splits/test.txt"), "w") as fh:
        fh.write("\n".join(files[:nt]) + "\n")
    with open(os.path.join(root, "splits/train.txt"), "w") as fh:
        fh.write("\n".join(files[nt:]) + "\n")
    for k in range(folds):
        with open(os.path.join(root, f"splits/fold{k + 1}.txt"), "w") as fh:
            fh.write("\n".join(files[k::folds]) + "\n")
    return root
