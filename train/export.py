"""ONNX export with the ibvsd metadata (DESIGN.md "ONNX keypoint model",
checked by src/detect/onnx/contract.rs), an onnxruntime-vs-torch check,
and a reference input/output pair for the Rust round-trip test."""

from __future__ import annotations

import json
import os

import numpy as np
import torch

from . import fit, models

H, W = 180, 320
OPSET = 17
TOL = 1e-4


def reference_image(seed: int = 0) -> np.ndarray:
    """A deterministic 8-bit RGB test image [H,W,3]: a bright quad on a
    textured background, so a trained model sees something like its data."""
    rng = np.random.default_rng(seed)
    img = rng.integers(40, 120, size=(H, W, 3)).astype(np.float32)
    yy, xx = np.mgrid[0:H, 0:W]
    quad = (np.abs(xx - 160) + np.abs(yy - 90) * 1.6) < 80
    img[quad] = [215, 205, 180]
    return np.clip(img, 0, 255).astype(np.uint8)


TTA = ("flip4", "none")
REFINE = ("lines", "none")


def export(
    run_or_ckpt: str,
    out: str,
    reference: str | None = None,
    threads: int = 2,
    reference_image_path: str | None = None,
    tta: str = "flip4",
    refine: str = "lines",
) -> dict:
    """Export `best.pt` of a run (or a .pt) to `out`; with `reference`, also
    write `reference`.png (the 8-bit RGB input) and `reference`.json (torch's
    corners/scores on it) for tests/it/onnx/trained.rs. `tta="flip4"` (rt
    only) puts the four-view flip ensemble (`models.FlipEnsemble`) in the
    graph; `refine="lines"` (rt only) adds `models.LineRefine` and the order
    rule near its ties (`models.Refined`) after it. The I/O contract is
    unchanged."""
    if tta not in TTA:
        raise ValueError(f"unknown tta {tta!r} ({', '.join(TTA)})")
    if refine not in REFINE:
        raise ValueError(f"unknown refine {refine!r} ({', '.join(REFINE)})")
    ckpt = run_or_ckpt
    if os.path.isdir(ckpt):
        ckpt = os.path.join(ckpt, "best.pt")
    arch, model, ck = fit.load_model(ckpt)
    scale, mean, std = models.PREPROCESS[arch]
    if arch in models.KEYPOINT_ARCHS:
        model = models.RTExport(model).eval()
        if tta == "flip4":
            model = models.FlipEnsemble(model).eval()
        if refine == "lines":
            model = models.Refined(model, models.LineRefine()).eval()
        outputs = ["corners", "scores"]
    else:
        outputs = ["corners"]
    dummy = torch.zeros(1, 3, H, W)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    torch.onnx.export(model, (dummy,), out, input_names=["image"], output_names=outputs, opset_version=OPSET, dynamo=False, do_constant_folding=True)

    import onnx

    m = onnx.load(out)
    meta = {
        "ibvsd.layout": "NCHW",
        "ibvsd.scale": repr(float(scale)),
        "ibvsd.mean": ",".join(repr(float(v)) for v in mean),
        "ibvsd.std": ",".join(repr(float(v)) for v in std),
        "ibvsd.corner_order": "TL,TR,BR,BL",
        # Not `ibvsd.*`: the daemon warns about unknown keys of its own prefix.
        "train.arch": arch,
        "train.input_size": f"{H}x{W}",
    }
    if arch in models.KEYPOINT_ARCHS:
        meta["train.width"] = str(ck["cfg"].get("width", 24))
        meta["train.tta"] = tta
        meta["train.refine"] = refine
    del m.metadata_props[:]
    for k, v in meta.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    m.producer_name = "ibvsd/train"
    onnx.checker.check_model(m)
    onnx.save(m, out)

    # Same input through torch and onnxruntime: the normalised reference image.
    if reference_image_path:
        from . import data

        img = data.read_image(reference_image_path)
    else:
        img = reference_image()
    x = (img.astype(np.float32) * scale - np.array(mean, np.float32)) / np.array(std, np.float32)
    x = np.ascontiguousarray(x.transpose(2, 0, 1)[None], dtype=np.float32)
    with torch.no_grad():
        t_out = model(torch.from_numpy(x))
    t_out = [t_out] if isinstance(t_out, torch.Tensor) else list(t_out)
    t_out = [t.numpy() for t in t_out]
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    sess = ort.InferenceSession(out, so, providers=["CPUExecutionProvider"])
    o_out = sess.run(outputs, {"image": x})
    diffs = {name: float(np.abs(a - b).max()) for name, a, b in zip(outputs, t_out, o_out)}
    if any(d > TOL for d in diffs.values()):
        raise RuntimeError(f"onnxruntime disagrees with torch: max |diff| {diffs} > {TOL}")
    res = {"onnx": out, "arch": arch, "bytes": os.path.getsize(out), "max_abs_diff": diffs, "metadata": meta}
    if reference:
        from PIL import Image

        Image.fromarray(img, "RGB").save(reference + ".png")
        ref = {
            "model": os.path.basename(out),
            "image": os.path.basename(reference) + ".png",
            "height": H,
            "width": W,
            "torch_corners": [float(v) for v in t_out[0].reshape(-1)],
            "torch_scores": [float(v) for v in t_out[1].reshape(-1)] if len(t_out) > 1 else None,
            "ort_corners": [float(v) for v in o_out[0].reshape(-1)],
        }
        with open(reference + ".json", "w") as f:
            json.dump(ref, f, separators=(",", ":"))
        res["reference"] = reference
    return res


def latency(path: str, threads: int = 2, runs: int = 200, warmup: int = 20) -> dict:
    """Median onnxruntime latency at 1x3x180x320 with `threads` intra-op threads."""
    import time

    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    x = np.random.default_rng(0).random((1, 3, H, W), dtype=np.float32)
    for _ in range(warmup):
        sess.run(None, {"image": x})
    ts = []
    for _ in range(runs):
        t = time.perf_counter()
        sess.run(None, {"image": x})
        ts.append(time.perf_counter() - t)
    med = float(np.median(ts))
    return {"model": path, "threads": threads, "runs": runs, "median_ms": 1000 * med, "inf_per_s": 1.0 / med, "p90_ms": 1000 * float(np.percentile(ts, 90))}
