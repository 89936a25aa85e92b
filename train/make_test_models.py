#!/usr/bin/env python3
"""Builds the tiny ONNX models that test and benchmark ibvsd's ONNX detector.

Uses only the `onnx` package (no torch): every model is written node by node
with fixed weights, so the Rust tests can recompute the expected corners from
the input image and compare to 1e-5. Run from the repository root:

    python3 train/make_test_models.py            # writes tests/data/models/*.onnx

The weights come from a seeded generator, so re-running gives byte-identical
files. Every valid model is also checked with onnxruntime when it is
installed (scripts/setup installs it).

Models (DESIGN.md "ONNX keypoint model": input `image`, output `corners`
[1,8] relative x1,y1..x4,y4 in TL,TR,BR,BL order, optional `scores` [1,4]):

  kp_valid.onnx        NCHW [1,3,180,320]; AveragePool to a 4x4 grid, Gemm
                       48->8 (corners) and Gemm 48->4 + Sigmoid (scores);
                       ImageNet mean/std in the metadata.
  kp_nometa.onnx       same graph shape, no metadata (defaults apply), no scores.
  kp_nhwc.onnx         NHWC [1,180,320,3] with ibvsd.layout=NHWC, scale 1/127.5,
                       mean 1,1,1 (pixels -> [-1, 1]).
  kp_bad_rank.onnx     input [3,180,320] (rank 3).
  kp_bad_channels.onnx input [1,1,180,320] (one channel).
  kp_bad_dtype.onnx    corners output is float64.
  kp_no_corners.onnx   output named `keypoints` instead of `corners`.
  kp_bad_order.onnx    ibvsd.corner_order = TL,TR,BL,BR.
  kp_bad_meta.onnx     ibvsd.mean has two values.
  kp_nan.onnx          corners contain NaN.
  kp_outside.onnx      corners outside the image (x = 1.3).
  kp_lowscore.onnx     scores ~0.007 (below any sensible threshold).
  kp_cnn.onnx          benchmark: 4 stride-2 3x3 convs (3->16->32->64->64) at
                       180x320, GlobalAveragePool, Gemm, Sigmoid; constant
                       weights built with ConstantOfShape so the file stays
                       tiny while the compute is that of a real small CNN.
"""

import os
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OUT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data", "models"))
H, W = 180, 320
GRID = 4  # AveragePool to GRID x GRID cells
OPSET = 17
IR_VERSION = 8  # onnxruntime 1.31 reads IR <= 11; 8 is plenty for opset 17

# Base corners (relative, TL,TR,BR,BL) that the Gemm bias encodes.
BASE = np.array([0.20, 0.25, 0.80, 0.22, 0.78, 0.80, 0.25, 0.75], dtype=np.float32)

IMAGENET = {
    "ibvsd.layout": "NCHW",
    "ibvsd.scale": "0.00392156862745098",
    "ibvsd.mean": "0.485,0.456,0.406",
    "ibvsd.std": "0.229,0.224,0.225",
    "ibvsd.corner_order": "TL,TR,BR,BL",
}


def weights(seed):
    """Gemm weights [48, 8] (small: corners move < ~0.1) and score weights."""
    rng = np.random.default_rng(seed)
    n = 3 * GRID * GRID
    w = rng.uniform(-0.004, 0.004, size=(n, 8)).astype(np.float32)
    ws = rng.uniform(-0.01, 0.01, size=(n, 4)).astype(np.float32)
    return w, ws


def head(nodes, inits, feat, w, bias, scores_bias=None, corners_dtype=TensorProto.FLOAT):
    """Gemm feature [1,48] -> corners [1,8] (+ Sigmoid Gemm -> scores [1,4])."""
    inits += [numpy_helper.from_array(w, "W"), numpy_helper.from_array(bias, "B")]
    outputs = []
    if corners_dtype == TensorProto.FLOAT:
        nodes.append(helper.make_node("Gemm", [feat, "W", "B"], ["corners"]))
    else:
        nodes.append(helper.make_node("Gemm", [feat, "W", "B"], ["corners_f"]))
        nodes.append(helper.make_node("Cast", ["corners_f"], ["corners"], to=corners_dtype))
    outputs.append(helper.make_tensor_value_info("corners", corners_dtype, [1, 8]))
    if scores_bias is not None:
        _, ws = weights(1)
        inits += [
            numpy_helper.from_array(ws, "WS"),
            numpy_helper.from_array(scores_bias.astype(np.float32), "BS"),
        ]
        nodes.append(helper.make_node("Gemm", [feat, "WS", "BS"], ["logits"]))
        nodes.append(helper.make_node("Sigmoid", ["logits"], ["scores"]))
        outputs.append(helper.make_tensor_value_info("scores", TensorProto.FLOAT, [1, 4]))
    return outputs


def grid_model(
    name,
    meta,
    bias=BASE,
    nhwc=False,
    scores_bias=np.full(4, 2.0),
    input_shape=None,
    corners_dtype=TensorProto.FLOAT,
    corners_name="corners",
):
    """image -> (Transpose) -> AveragePool 4x4 grid -> Flatten -> head."""
    nodes, inits = [], []
    shape = input_shape or ([1, H, W, 3] if nhwc else [1, 3, H, W])
    x = "image"
    if nhwc:
        nodes.append(helper.make_node("Transpose", [x], ["nchw"], perm=[0, 3, 1, 2]))
        x = "nchw"
    kh, kw = H // GRID, W // GRID
    if len(shape) == 4:
        nodes.append(helper.make_node("AveragePool", [x], ["pooled"], kernel_shape=[kh, kw], strides=[kh, kw]))
        nodes.append(helper.make_node("Flatten", ["pooled"], ["feat"], axis=1))
        feat = "feat"
        n_feat = shape[1] * GRID * GRID if not nhwc else 3 * GRID * GRID
    else:
        # rank-3 input: a graph that runs, but not on the contract's shape.
        nodes.append(helper.make_node("ReduceMean", [x], ["m"], axes=[1, 2], keepdims=0))
        nodes.append(helper.make_node("Unsqueeze", ["m", "ax0"], ["feat"]))
        inits.append(numpy_helper.from_array(np.array([0], dtype=np.int64), "ax0"))
        feat = "feat"
        n_feat = shape[0]
    w, _ = weights(0)
    w = w[:n_feat]
    outputs = head(nodes, inits, feat, w, bias.astype(np.float32), scores_bias, corners_dtype)
    if corners_name != "corners":
        nodes.append(helper.make_node("Identity", ["corners"], [corners_name]))
        outputs[0] = helper.make_tensor_value_info(corners_name, corners_dtype, [1, 8])
    if scores_bias is not None and n_feat != 3 * GRID * GRID:
        raise ValueError("scores head needs 48 features")
    graph = helper.make_graph(
        nodes,
        name,
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, shape)],
        outputs,
        inits,
    )
    return finish(graph, meta)


def finish(graph, meta):
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = IR_VERSION
    model.producer_name = "ibvsd/train/make_test_models.py"
    for k, v in (meta or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(model, full_check=True)
    return model


def cnn_model():
    """A small real CNN for the benchmark (compute-bound convs at 180x320)."""
    nodes, inits = [], []
    chans = [3, 16, 32, 64, 64]
    x = "image"
    for i in range(len(chans) - 1):
        cin, cout = chans[i], chans[i + 1]
        wshape = np.array([cout, cin, 3, 3], dtype=np.int64)
        inits.append(numpy_helper.from_array(wshape, f"s{i}"))
        value = helper.make_tensor(f"v{i}", TensorProto.FLOAT, [1], [1.0 / (cin * 9)])
        nodes.append(helper.make_node("ConstantOfShape", [f"s{i}"], [f"w{i}"], value=value))
        nodes.append(
            helper.make_node("Conv", [x, f"w{i}"], [f"c{i}"], kernel_shape=[3, 3], strides=[2, 2], pads=[1, 1, 1, 1])
        )
        nodes.append(helper.make_node("Relu", [f"c{i}"], [f"r{i}"]))
        x = f"r{i}"
    nodes.append(helper.make_node("GlobalAveragePool", [x], ["gap"]))
    nodes.append(helper.make_node("Flatten", ["gap"], ["feat"], axis=1))
    inits.append(numpy_helper.from_array(np.array([64, 8], dtype=np.int64), "sw"))
    value = helper.make_tensor("vw", TensorProto.FLOAT, [1], [0.01])
    nodes.append(helper.make_node("ConstantOfShape", ["sw"], ["W"], value=value))
    inits.append(numpy_helper.from_array(np.zeros(8, dtype=np.float32), "B"))
    nodes.append(helper.make_node("Gemm", ["feat", "W", "B"], ["logits"]))
    nodes.append(helper.make_node("Sigmoid", ["logits"], ["corners"]))
    graph = helper.make_graph(
        nodes,
        "kp_cnn",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, H, W])],
        [helper.make_tensor_value_info("corners", TensorProto.FLOAT, [1, 8])],
        inits,
    )
    return finish(graph, dict(IMAGENET))


def build():
    nan = BASE.copy()
    nan[3] = np.nan
    outside = BASE.copy()
    outside[2] = 1.3
    nhwc_meta = {
        "ibvsd.layout": "NHWC",
        "ibvsd.scale": "0.00784313725490196",
        "ibvsd.mean": "1,1,1",
        "ibvsd.std": "1,1,1",
        "ibvsd.corner_order": "TL,TR,BR,BL",
    }
    return {
        "kp_valid": grid_model("kp_valid", IMAGENET),
        "kp_nometa": grid_model("kp_nometa", None, scores_bias=None),
        "kp_nhwc": grid_model("kp_nhwc", nhwc_meta, nhwc=True),
        "kp_bad_rank": grid_model("kp_bad_rank", IMAGENET, input_shape=[3, H, W], scores_bias=None),
        "kp_bad_channels": grid_model("kp_bad_channels", IMAGENET, input_shape=[1, 1, H, W], scores_bias=None),
        "kp_bad_dtype": grid_model("kp_bad_dtype", IMAGENET, corners_dtype=TensorProto.DOUBLE),
        "kp_no_corners": grid_model("kp_no_corners", IMAGENET, corners_name="keypoints"),
        "kp_bad_order": grid_model("kp_bad_order", {**IMAGENET, "ibvsd.corner_order": "TL,TR,BL,BR"}),
        "kp_bad_meta": grid_model("kp_bad_meta", {**IMAGENET, "ibvsd.mean": "0.5,0.5"}),
        "kp_nan": grid_model("kp_nan", IMAGENET, bias=nan),
        "kp_outside": grid_model("kp_outside", IMAGENET, bias=outside),
        "kp_lowscore": grid_model("kp_lowscore", IMAGENET, scores_bias=np.full(4, -5.0)),
        "kp_cnn": cnn_model(),
    }


def smoke(path, shape):
    """Run a model once with onnxruntime, if installed (a sanity check only)."""
    try:
        import onnxruntime as ort
    except ImportError:
        return
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    x = np.random.default_rng(3).uniform(-1, 1, size=shape).astype(np.float32)
    out = sess.run(None, {"image": x})
    print(f"  ran {os.path.basename(path)}: corners {np.round(out[0].ravel(), 3)}")


def write_reference():
    """The grid models' weights as JSON, so Rust tests recompute the outputs:
    corners[j] = sum_k f[k] W[k][j] + B[j], scores = sigmoid(f WS + BS), with
    f[c*16 + gy*4 + gx] the mean of the normalised channel c over grid cell
    (gy, gx) of the 320x180 input."""
    import json

    def f32(a):  # 9 significant digits round-trip a float32 exactly
        return [[float(f"{x:.9g}") for x in row] for row in a]

    w, _ = weights(0)
    _, ws = weights(1)
    ref = {
        "grid": GRID,
        "height": H,
        "width": W,
        "W": f32(w),
        "B": BASE.tolist(),
        "WS": f32(ws),
        "BS_valid": [2.0] * 4,
        "BS_lowscore": [-5.0] * 4,
    }
    path = os.path.join(OUT, "kp_grid_reference.json")
    with open(path, "w") as f:
        json.dump(ref, f, indent=None, separators=(",", ":"))
        f.write("\n")
    print(f"{path}: {os.path.getsize(path)} bytes")


def main():
    os.makedirs(OUT, exist_ok=True)
    write_reference()
    for name, model in build().items():
        path = os.path.join(OUT, name + ".onnx")
        onnx.save(model, path)
        print(f"{path}: {os.path.getsize(path)} bytes")
        if name in ("kp_valid", "kp_nometa", "kp_cnn"):
            smoke(path, [1, 3, H, W])
        elif name == "kp_nhwc":
            smoke(path, [1, H, W, 3])
    return 0


if __name__ == "__main__":
    sys.exit(main())
