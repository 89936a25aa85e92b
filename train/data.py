"""Dataset reader (the `ibvsd dataset generate` format), corner
permutations for flips, and photometric augmentation.

DIR/labels.csv: `file,x1,y1,x2,y2,x3,y3,x4,y4`, relative coordinates
(u/W, v/H) in TL,TR,BR,BL order, or eight `nan` for a frame with no tea
bag in view (`has_bag`); DIR/images/*.png RGB 320x180;
DIR/splits/*.txt: one file (relative to DIR) per line.
"""

from __future__ import annotations

import csv
import hashlib
import os
from dataclasses import dataclass

import numpy as np
import torch

H, W = 180, 320

# New order taken from old (0-based) indices, DESIGN.md "Augmentation
# relabelling" ([2,1,4,3], [4,3,2,1], [3,4,1,2] 1-based).
PERM_HFLIP = (1, 0, 3, 2)
PERM_VFLIP = (3, 2, 1, 0)
PERM_ROT180 = (2, 3, 0, 1)


class DatasetError(Exception):
    """A dataset file is missing or malformed (message names file and line)."""


@dataclass
class Dataset:
    root: str
    files: list[str]
    labels: np.ndarray  # [N, 8] float32 relative coords

    def __len__(self):
        return len(self.files)


def read_labels(root: str) -> dict[str, np.ndarray]:
    path = os.path.join(root, "labels.csv")
    if not os.path.exists(path):
        raise DatasetError(f"{path}: no labels.csv (is {root} a dataset directory?)")
    out: dict[str, np.ndarray] = {}
    with open(path, newline="") as f:
        r = csv.reader(f)
        header = next(r, None)
        want = ["file", "x1", "y1", "x2", "y2", "x3", "y3", "x4", "y4"]
        if header is None or [h.strip() for h in header[:9]] != want:
            raise DatasetError(f"{path}: header {header!r}, expected {','.join(want)}")
        for lineno, row in enumerate(r, start=2):
            if not row:
                continue
            if len(row) < 9:
                raise DatasetError(f"{path}:{lineno}: {len(row)} fields, expected 9")
            try:
                v = np.array([float(x) for x in row[1:9]], dtype=np.float32)
            except ValueError as e:
                raise DatasetError(f"{path}:{lineno}: {e}") from None
            # All eight `nan`: a frame with no tea bag in view (renderer v4's
            # empty frames); anything else non-finite is an error.
            if not np.all(np.isfinite(v)) and not np.all(np.isnan(v)):
                raise DatasetError(f"{path}:{lineno}: non-finite coordinate (a frame without a tea bag has all eight `nan`)")
            out[row[0]] = v
    return out


def has_bag(labels: np.ndarray) -> np.ndarray:
    """[N] bool: the frame shows a tea bag (its label is not all `nan`)."""
    return np.isfinite(np.asarray(labels)).all(-1)


def read_list(root: str, list_path: str | None) -> list[str] | None:
    if list_path is None:
        return None
    p = list_path if os.path.isabs(list_path) or os.path.exists(list_path) else os.path.join(root, list_path)
    if not os.path.exists(p):
        raise DatasetError(f"{list_path}: no such list (also looked in {root})")
    with open(p) as f:
        return [ln.strip() for ln in f if ln.strip()]


def load(root: str, list_path: str | None = None, files: list[str] | None = None) -> Dataset:
    labels = read_labels(root)
    if files is None:
        files = read_list(root, list_path)
    if files is None:
        files = sorted(labels)
    missing = [f for f in files if f not in labels]
    if missing:
        raise DatasetError(f"{root}/labels.csv has no row for {missing[0]} ({len(missing)} files of the list)")
    return Dataset(root, list(files), np.stack([labels[f] for f in files]) if files else np.zeros((0, 8), np.float32))


def load_many(roots: str, list_path: str | None = None) -> Dataset:
    """Comma-separated dataset directories as one dataset (file paths made
    absolute; each directory's own `list_path` is used)."""
    parts = [r for r in roots.split(",") if r]
    if len(parts) == 1:
        return load(parts[0], list_path)
    files, labels = [], []
    for r in parts:
        d = load(r, list_path)
        files += [os.path.abspath(os.path.join(r, f)) for f in d.files]
        labels.append(d.labels)
    return Dataset(parts[0], files, np.concatenate(labels))


def read_image(path: str) -> np.ndarray:
    """HxWx3 uint8 RGB; resized to 320x180 if the file has another size."""
    from PIL import Image

    with Image.open(path) as im:
        im = im.convert("RGB")
        if im.size != (W, H):
            im = im.resize((W, H), Image.BILINEAR)
        return np.asarray(im, dtype=np.uint8)


def images(ds: Dataset, cache: bool = True, log=print) -> np.ndarray:
    """All images of `ds` as [N,H,W,3] uint8, decoded once and cached as a
    memory-mapped .npy under DIR/.cache/ (keyed by the file list)."""
    key = hashlib.sha1("\n".join(ds.files).encode()).hexdigest()[:16]
    cdir = os.path.join(ds.root, ".cache")
    cpath = os.path.join(cdir, f"img-{key}.npy")
    if cache and os.path.exists(cpath):
        arr = np.load(cpath, mmap_mode="r")
        if arr.shape == (len(ds), H, W, 3):
            return arr
    if cache:
        os.makedirs(cdir, exist_ok=True)
        tmp = cpath + ".tmp.npy"
        arr = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.uint8, shape=(len(ds), H, W, 3))
    else:
        arr = np.empty((len(ds), H, W, 3), np.uint8)
    for i, f in enumerate(ds.files):
        arr[i] = read_image(os.path.join(ds.root, f))
        if log and (i + 1) % 2000 == 0:
            log(f"decoded {i + 1}/{len(ds)} images")
    if cache:
        arr.flush()
        del arr
        os.replace(tmp, cpath)
        return np.load(cpath, mmap_mode="r")
    return arr


# ----------------------------------------------------------------------------
# Geometric flips (labels [N,8] relative)


def flip_labels(y: np.ndarray | torch.Tensor, h: bool, v: bool):
    """Flip relative corners horizontally and/or vertically and relabel.

    DESIGN.md's permutations (hflip [2,1,4,3], vflip [4,3,2,1], 180° [3,4,1,2])
    restore the clockwise order a mirror reverses; they also give the right
    first corner for a roughly axis-aligned quad. For a strongly rotated quad
    the corner with the smallest u+v after the flip can be another one, so
    the order is then cyclically shifted to the contract's first corner —
    exactly what the dataset labels (the renderer's `corner_order`) use."""
    torch_in = isinstance(y, torch.Tensor)
    pts = y.reshape(*y.shape[:-1], 4, 2)
    pts = pts.clone() if torch_in else pts.copy()
    perm = (0, 1, 2, 3)
    if h:
        pts[..., 0] = 1.0 - pts[..., 0]
        perm = tuple(perm[i] for i in PERM_HFLIP)
    if v:
        pts[..., 1] = 1.0 - pts[..., 1]
        perm = tuple(perm[i] for i in PERM_VFLIP)
    pts = pts[..., list(perm), :]
    pts = _start_at_first_corner(pts)
    return pts.reshape(y.shape)


def _start_at_first_corner(pts):
    """Cyclic shift of clockwise [...,4,2] points so that the one with the
    smallest u+v in pixels (ties: smaller v) comes first."""
    if isinstance(pts, torch.Tensor):
        key = pts[..., 0] * W + pts[..., 1] * H + 1e-7 * pts[..., 1] * H
        first = key.argmin(-1, keepdim=True)
        idx = (first + torch.arange(4)) % 4
        return torch.gather(pts, -2, idx.unsqueeze(-1).expand(*idx.shape, 2))
    key = pts[..., 0] * W + pts[..., 1] * H + 1e-7 * pts[..., 1] * H
    first = key.argmin(-1)[..., None]
    idx = (first + np.arange(4)) % 4
    return np.take_along_axis(pts, np.repeat(idx[..., None], 2, -1), -2)


def order_corners(p: np.ndarray) -> np.ndarray:
    """The contract rule on 4 points [4,2] (pixels or relative with equal
    aspect not required: the rule is applied in pixel space): sort clockwise
    by angle about the centroid (y down), start at the smallest u+v (ties:
    smaller v). Used by tests to check the permutations."""
    px = p * np.array([W, H])
    c = px.mean(0)
    idx = sorted(range(4), key=lambda i: np.arctan2(px[i, 1] - c[1], px[i, 0] - c[0]))
    first = min(range(4), key=lambda k: (px[idx[k], 0] + px[idx[k], 1], px[idx[k], 1]))
    idx = idx[first:] + idx[:first]
    return p[idx]


# ----------------------------------------------------------------------------
# Batches and photometric augmentation (on float tensors in [0,255])


def to_tensor(batch_u8: np.ndarray) -> torch.Tensor:
    """[N,H,W,3] uint8 -> [N,3,H,W] float32 in [0,255] (channels_last)."""
    # A copy: the cache is a read-only memmap, which torch will not wrap.
    t = torch.from_numpy(np.array(batch_u8, dtype=np.uint8)).permute(0, 3, 1, 2).float()
    return t.contiguous(memory_format=torch.channels_last)


def normalise(x: torch.Tensor, scale: float, mean, std) -> torch.Tensor:
    m = torch.tensor(mean, dtype=x.dtype).view(1, 3, 1, 1)
    s = torch.tensor(std, dtype=x.dtype).view(1, 3, 1, 1)
    return (x * scale - m) / s


def photometric(x: torch.Tensor, g: torch.Generator, strength: float = 1.0) -> torch.Tensor:
    """Brightness, contrast, per-channel gain (colour), a tone curve, Gaussian
    noise and an occasional 3x3 blur; x in [0,255], returns [0,255]."""
    n = x.shape[0]

    def u(lo, hi, *shape):
        return lo + (hi - lo) * torch.rand(n, *shape, generator=g)

    s = strength
    x = x * (1.0 / 255.0)
    # Tone curve x + a x (1 - x) (monotonic for |a| < 1): a gamma-like
    # change at a fraction of the cost of a per-image pow.
    x = x.addcmul_(x * u(-0.4 * s, 0.4 * s, 1, 1, 1), 1.0 - x)
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    # contrast c about the mean, brightness gain b, per-channel colour gain,
    # offset o, folded into one affine pass: x*A + B.
    c = u(1 - 0.35 * s, 1 + 0.35 * s, 1, 1, 1)
    gain = u(1 - 0.35 * s, 1 + 0.25 * s, 1, 1, 1) * u(1 - 0.1 * s, 1 + 0.1 * s, 3, 1, 1)
    A = c * gain
    B = mean * (1 - c) * gain + u(-0.06 * s, 0.06 * s, 1, 1, 1)
    x = x.mul_(A).add_(B)
    blur = torch.rand(n, generator=g) < 0.25 * s
    if blur.any():
        k = torch.tensor([1.0, 2.0, 1.0])
        k = (k[:, None] * k[None, :]) / 16.0
        k = k.expand(3, 1, 3, 3).contiguous()
        x[blur] = torch.nn.functional.conv2d(x[blur], k, padding=1, groups=3)
    sigma = u(0, 0.03 * s, 1, 1, 1)
    x = x.add_(torch.randn(x.shape, generator=g).mul_(sigma))
    return x.clamp_(0, 1).mul_(255.0).contiguous(memory_format=torch.channels_last)


def random_flips(x: torch.Tensor, y: torch.Tensor, g: torch.Generator):
    """Per-sample random horizontal / vertical flip with relabelling."""
    n = x.shape[0]
    hf = torch.rand(n, generator=g) < 0.5
    vf = torch.rand(n, generator=g) < 0.5
    x = x.clone()
    y = y.clone()
    for mask, h, v, dims in ((hf & ~vf, True, False, [3]), (~hf & vf, False, True, [2]), (hf & vf, True, True, [2, 3])):
        if mask.any():
            x[mask] = torch.flip(x[mask], dims)
            y[mask] = flip_labels(y[mask], h, v)
    return x.contiguous(memory_format=torch.channels_last), y
