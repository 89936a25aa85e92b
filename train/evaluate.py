"""Per-corner MAE of an ONNX model on a dataset list, through
onnxruntime with the model's own metadata preprocessing (what the Rust
detector does), so a number here is the exported model's number."""

from __future__ import annotations

import numpy as np

from . import data, metrics


# The daemon's default minimum corner score (src/detect/onnx.rs).
MIN_SCORE = 0.5


def preprocess_from(sess):
    meta = sess.get_modelmeta().custom_metadata_map
    scale = float(meta.get("ibvsd.scale", 1 / 255))
    mean = np.array([float(v) for v in meta.get("ibvsd.mean", "0,0,0").split(",")], np.float32)
    std = np.array([float(v) for v in meta.get("ibvsd.std", "1,1,1").split(",")], np.float32)
    layout = meta.get("ibvsd.layout", "NCHW").upper()
    return scale, mean, std, layout


def subset_of(roots: str, files: list[str]) -> list[str] | None:
    """The `condition` (or `subset`) column of DIR/frames.csv per file, when present."""
    import csv
    import os

    table = {}
    for r in roots.split(","):
        p = os.path.join(r, "frames.csv")
        if not os.path.exists(p):
            return None
        with open(p, newline="") as f:
            for row in csv.DictReader(f):
                name = row.get("condition") or row.get("subset")
                if name is None:
                    return None
                table[row["file"]] = name
                table[os.path.abspath(os.path.join(r, row["file"]))] = name
    try:
        return [table[f] for f in files]
    except KeyError:
        return None


def evaluate(model: str, root: str, list_path: str | None, threads: int = 2, limit: int | None = None) -> dict:
    import onnxruntime as ort

    ds = data.load_many(root, list_path)
    if limit:
        ds = data.Dataset(ds.root, ds.files[:limit], ds.labels[:limit])
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    sess = ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])
    scale, mean, std, layout = preprocess_from(sess)
    imgs = data.images(ds, cache=True, log=None)
    preds = np.zeros((len(ds), 8), np.float32)
    scores = np.ones((len(ds), 4), np.float32)
    outputs = [o.name for o in sess.get_outputs()]
    for i in range(len(ds)):
        x = (np.asarray(imgs[i], np.float32) * scale - mean) / std
        x = x[None] if layout == "NHWC" else x.transpose(2, 0, 1)[None]
        out = sess.run(outputs, {"image": np.ascontiguousarray(x, np.float32)})
        preds[i] = out[outputs.index("corners")].reshape(8)
        if "scores" in outputs:
            scores[i] = out[outputs.index("scores")].reshape(4)
    bag = data.has_bag(ds.labels)
    s = metrics.summary(preds[bag], ds.labels[bag]) if bag.any() else {"n": 0}
    # Frames without a tea bag: a false positive is a frame whose every
    # corner scores at least the daemon's default threshold (0.5).
    accepted = scores.min(1) >= MIN_SCORE
    s["empty_frames"] = int((~bag).sum())
    s["false_positives"] = int((accepted & ~bag).sum())
    s["bag_frames_accepted"] = int((accepted & bag).sum())
    subsets = subset_of(root, ds.files)
    if subsets:
        s["subsets"] = {}
        for name in sorted(set(subsets)):
            ix = np.array([i for i, v in enumerate(subsets) if v == name])
            b = ix[bag[ix]]
            s["subsets"][name] = metrics.summary(preds[b], ds.labels[b]) if len(b) else {"n": 0}
            s["subsets"][name]["accepted"] = int(accepted[ix].sum())
    s["model"] = model
    s["data"] = root
    s["list"] = list_path
    return s, preds, ds
