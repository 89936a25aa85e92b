"""Per-corner MAE of an ONNX model on a dataset list, through
onnxruntime with the model's own metadata preprocessing (what the Rust
detector does), so a number here is the exported model's number."""

from __future__ import annotations

import numpy as np

from . import data, metrics


def preprocess_from(sess):
    meta = sess.get_modelmeta().custom_metadata_map
    scale = float(meta.get("ibvsd.scale", 1 / 255))
    mean = np.array([float(v) for v in meta.get("ibvsd.mean", "0,0,0").split(",")], np.float32)
    std = np.array([float(v) for v in meta.get("ibvsd.std", "1,1,1").split(",")], np.float32)
    layout = meta.get("ibvsd.layout", "NCHW").upper()
    return scale, mean, std, layout


def evaluate(model: str, root: str, list_path: str | None, threads: int = 2, limit: int | None = None) -> dict:
    import onnxruntime as ort

    ds = data.load(root, list_path)
    if limit:
        ds = data.Dataset(ds.root, ds.files[:limit], ds.labels[:limit])
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    sess = ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])
    scale, mean, std, layout = preprocess_from(sess)
    imgs = data.images(ds, cache=True, log=None)
    preds = np.zeros((len(ds), 8), np.float32)
    for i in range(len(ds)):
        x = (np.asarray(imgs[i], np.float32) * scale - mean) / std
        x = x[None] if layout == "NHWC" else x.transpose(2, 0, 1)[None]
        preds[i] = sess.run(["corners"], {"image": np.ascontiguousarray(x, np.float32)})[0].reshape(8)
    s = metrics.summary(preds, ds.labels)
    s["model"] = model
    s["data"] = root
    s["list"] = list_path
    return s, preds, ds
