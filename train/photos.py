"""Build a photo bank: square crops of real photographs for the renderer's
photo tables and photo-printed distractors (`sim/src/render/photo.rs`,
`train_dataset --photos DIR`).

A detector trained only on procedural textures learns one renderer; real
photographs under and around the tea bag teach it real-world texture
statistics. Nothing can be downloaded here, so the sources are photographs
that ship in packages: scikit-image's sample images (PyPI) and the desktop
wallpapers of Debian's `plasma-workspace-wallpapers`, `ukui-wallpapers` and
`lomiri-wallpapers`. Any folder of the user's own photographs (shots of the
real bench and table are best) can be added with `--source`.

Each photo gives `--crops` square crops at random scales, seeded by the
seed and the file's content, written as 512x512 PNGs named
`STEM-HASH-K.png` (HASH: the first 6 hex digits of the file's SHA-1), so the
bank (and every dataset that names its files) is reproducible from the same
photographs and seed, wherever they are installed.
"""

from __future__ import annotations

import hashlib
import os
import random

from PIL import Image

SIDE = 512
EXTS = (".png", ".jpg", ".jpeg")
# Synthetic images, tiny icons, screenshots of a desktop: not photographs.
SKIP = ("chessboard", "phantom", "horse", "logo", "color.png", "screenshot", "microaneurysms", "clock_motion")


def default_sources() -> list[str]:
    out = []
    try:
        import skimage.data

        out.append(skimage.data.data_dir)
    except ImportError:
        pass
    for d in ("/usr/share/wallpapers", "/usr/share/backgrounds", "/usr/share/ukui-background-properties"):
        if os.path.isdir(d):
            out.append(d)
    return out


def find_photos(sources: list[str], min_side: int = 256) -> list[str]:
    """Every PNG/JPEG under `sources` at least `min_side` px on its short
    side; of several sizes of one wallpaper (`Name/contents/images/WxH.jpg`),
    only the largest."""
    best: dict[str, tuple[int, str]] = {}
    for src in sources:
        for root, _, files in os.walk(src):
            for f in sorted(files):
                p = os.path.join(root, f)
                if not f.lower().endswith(EXTS) or any(s in p.lower() for s in SKIP):
                    continue
                try:
                    with Image.open(p) as im:
                        w, h = im.size
                except OSError:
                    continue
                if min(w, h) < min_side:
                    continue
                parts = p.split(os.sep)
                key = os.sep.join(parts[:-3]) if "contents" in parts else p
                if key not in best or w * h > best[key][0]:
                    best[key] = (w * h, p)
    return sorted(p for _, p in best.values())


def build(out: str, sources: list[str] | None = None, crops: int = 3, seed: int = 0) -> dict:
    sources = sources or default_sources()
    photos = find_photos(sources)
    if not photos:
        raise SystemExit(f"no photographs found under {sources}: install scikit-image or the wallpaper packages, or pass --source DIR")
    os.makedirs(out, exist_ok=True)
    written = []
    for p in photos:
        with open(p, "rb") as f:
            digest = hashlib.sha1(f.read()).hexdigest()
        # Named and cropped by content, not by path or listing order: the
        # same photographs give the same bank wherever they are installed.
        tag = digest[:6]
        rng = random.Random(f"{seed}-{digest}")
        with Image.open(p) as im:
            img = im.convert("RGB")
        w, h = img.size
        stem = os.path.splitext(os.path.basename(p))[0]
        if "contents" in p.split(os.sep):
            stem = p.split(os.sep)[-4]
        for k in range(crops):
            # From the whole short side down to a fifth of it: wide views
            # for tables, close-ups (fine texture) for prints.
            s = int(min(w, h) * rng.uniform(0.2, 1.0))
            x, y = rng.randint(0, w - s), rng.randint(0, h - s)
            crop = img.crop((x, y, x + s, y + s)).resize((SIDE, SIDE), Image.BILINEAR)
            name = f"{stem}-{tag}-{k}.png"
            crop.save(os.path.join(out, name))
            written.append(name)
    return {"out": out, "sources": sources, "photos": len(photos), "files": len(written), "seed": seed}

