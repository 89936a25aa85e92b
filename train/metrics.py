"""Per-corner errors, learning-curve files and PNG plots."""

from __future__ import annotations

import csv
import os

import numpy as np

H, W = 180, 320
CORNERS = ("TL", "TR", "BR", "BL")


def per_corner_mae(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """[4] mean absolute error of each corner in relative units, averaged
    over images and the corner's two coordinates (x = u/W, y = v/H)."""
    e = np.abs(np.asarray(pred, np.float64) - np.asarray(true, np.float64)).reshape(-1, 4, 2)
    return e.mean(axis=(0, 2))


def per_corner_px(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """[4] mean Euclidean error of each corner in pixels of the 320x180 image."""
    d = (np.asarray(pred, np.float64) - np.asarray(true, np.float64)).reshape(-1, 4, 2) * np.array([W, H])
    return np.sqrt((d**2).sum(-1)).mean(0)


# The truth is a near-tie of the corner-order rule when its two smallest
# u+v (px) are closer than this (same constant as src/dataset/metrics.rs).
NEAR_TIE_PX = 2.0


def order_swaps(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """[N] bool: the predicted quad is closer to the truth (summed pixel
    distance of the four corners) with its labels shifted cyclically — the
    corners were found but numbered from another corner. Near a tie of the
    order rule (a quad turned ~45°) that costs a whole side on every
    corner, so a few such images outweigh all sub-pixel error; the summary
    keeps them apart (as `ibvsd eval` does)."""
    p = np.asarray(pred, np.float64).reshape(-1, 4, 2) * np.array([W, H])
    t = np.asarray(true, np.float64).reshape(-1, 4, 2) * np.array([W, H])
    d = np.stack([np.sqrt(((np.roll(p, -k, axis=1) - t) ** 2).sum(-1)).sum(-1) for k in range(4)], 1)
    return (d[:, 1:] < d[:, :1]).any(1)


def order_margin_px(corners: np.ndarray) -> np.ndarray:
    """[N] gap (px) between the two smallest u+v of each quad."""
    c = np.asarray(corners, np.float64).reshape(-1, 4, 2)
    s = np.sort(c[..., 0] * W + c[..., 1] * H, axis=1)
    return s[:, 1] - s[:, 0]


def summary(pred, true) -> dict:
    mae = per_corner_mae(pred, true)
    px = per_corner_px(pred, true)
    swap = order_swaps(pred, true)
    keep = ~swap
    in_order = float(per_corner_mae(np.asarray(pred)[keep], np.asarray(true)[keep]).max()) if keep.any() else None
    return {
        "n": int(np.asarray(true).shape[0]),
        "mae": [float(v) for v in mae],
        "max_mae": float(mae.max()),
        "mean_mae": float(mae.mean()),
        "px": [float(v) for v in px],
        "order_swaps": int(swap.sum()),
        "near_ties": int((order_margin_px(true) < NEAR_TIE_PX).sum()),
        "max_mae_in_order": in_order,
    }


def format_summary(s: dict) -> str:
    if not s.get("n"):
        out = "n=0 (no frame with a tea bag)"
    else:
        out = _format_errors(s)
    if s.get("empty_frames"):
        out += f"; empty frames {s['empty_frames']}, false positives {s['false_positives']} ({100.0 * s['false_positives'] / s['empty_frames']:.1f} %)"
    if "accepted" in s:
        out += f"; accepted {s['accepted']}"
    return out


def _format_errors(s: dict) -> str:
    mae = " ".join(f"{c}={v:.5f}" for c, v in zip(CORNERS, s["mae"]))
    px = " ".join(f"{c}={v:.2f}" for c, v in zip(CORNERS, s["px"]))
    out = f"n={s['n']} per-corner MAE (relative) {mae} max={s['max_mae']:.5f}; mean error (px) {px}"
    if "order_swaps" in s:
        m = s["max_mae_in_order"]
        rest = "n/a" if m is None else f"{m:.5f}"
        out += f"; order swaps {s['order_swaps']} (near-ties {s['near_ties']}), max without them {rest}"
    return out


def write_csv(path: str, header: list[str], rows: list[list]):
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in r])


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        return plt
    except ImportError:
        return None


def plot_lines(path: str, series: dict[str, tuple[list, list]], xlabel: str, ylabel: str, title: str, logy=True):
    """Line plot to PNG (matplotlib; a plain pillow rendering without it)."""
    plt = _pyplot()
    if plt is not None:
        fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
        for name, (xs, ys) in series.items():
            ax.plot(xs, ys, label=name)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        if logy and all(min(ys) > 0 for _, ys in series.values() if ys):
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
        return
    _pillow_lines(path, series, title)


def plot_bars(path: str, groups: list[str], values: np.ndarray, labels: list[str], ylabel: str, title: str):
    """Grouped bars: values [len(groups), len(labels)]."""
    plt = _pyplot()
    values = np.asarray(values)
    if plt is None:
        _pillow_lines(path, {lab: (list(range(len(groups))), list(values[:, j])) for j, lab in enumerate(labels)}, title)
        return
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    nb = len(labels)
    x = np.arange(len(groups))
    for j, lab in enumerate(labels):
        ax.bar(x + (j - (nb - 1) / 2) * 0.8 / nb, values[:, j], 0.8 / nb, label=lab)
    ax.set_xticks(x, groups)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3, axis="y")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _pillow_lines(path, series, title):
    from PIL import Image, ImageDraw

    im = Image.new("RGB", (700, 420), "white")
    d = ImageDraw.Draw(im)
    d.text((10, 5), title, fill="black")
    allx = [x for xs, _ in series.values() for x in xs] or [0, 1]
    ally = [y for _, ys in series.values() for y in ys] or [0, 1]
    x0, x1, y0, y1 = min(allx), max(allx) or 1, min(ally), max(ally)
    if y1 == y0:
        y1 = y0 + 1
    if x1 == x0:
        x1 = x0 + 1
    colors = ["blue", "red", "green", "orange", "purple", "black"]
    for i, (name, (xs, ys)) in enumerate(series.items()):
        pts = [(40 + 640 * (x - x0) / (x1 - x0), 400 - 370 * (y - y0) / (y1 - y0)) for x, y in zip(xs, ys)]
        if len(pts) > 1:
            d.line(pts, fill=colors[i % 6], width=2)
        d.text((500, 20 + 14 * i), name, fill=colors[i % 6])
    im.save(path)
