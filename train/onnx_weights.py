"""Recover a trainable keypoint net (RTNet, EfficientNet-Lite) from its
exported ONNX model.

Why: the shipped model is the ONNX file; its PyTorch checkpoint is a build
output that is not committed. To fine-tune the shipped model (more steps,
more data, a user's own robot images) we rebuild the network from the
ONNX initialisers. The exporter folds each BatchNorm into the convolution
before it, so the recovered network carries the folded weights with its
BatchNorms set to the identity (weight 1, bias = folded bias, mean 0,
variance 1 - eps); the checkpoint is marked `bn_folded`, and `fit` keeps
those BatchNorms frozen (eval mode) while fine-tuning, so training starts
from exactly the shipped function.

Convolutions are matched by execution order: the ONNX graph lists its Conv
nodes in the order the traced forward pass ran them, which is the order in
which forward hooks see the network's Conv2d modules.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from . import models


def _conv_order(net: nn.Module) -> list[tuple[nn.Conv2d, nn.BatchNorm2d | None]]:
    """Conv2d modules in forward order, each with the BatchNorm that follows
    it (None for the biased 1x1 laterals and the head's last conv)."""
    bn_after: dict[int, nn.BatchNorm2d] = {}
    for mod in net.modules():
        if isinstance(mod, nn.Sequential):
            kids = list(mod.children())
            for a, b in zip(kids, kids[1:]):
                if isinstance(a, nn.Conv2d) and isinstance(b, nn.BatchNorm2d):
                    bn_after[id(a)] = b
    order: list[nn.Conv2d] = []
    hooks = [m.register_forward_hook(lambda m, i, o: order.append(m)) for m in net.modules() if isinstance(m, nn.Conv2d)]
    try:
        with torch.no_grad():
            net.eval()
            net.heatmaps(torch.zeros(1, 3, models.H, models.W))
    finally:
        for h in hooks:
            h.remove()
    return [(c, bn_after.get(id(c))) for c in order]


def rt_from_onnx(path: str) -> models.RTNet:
    """The RTNet whose (eval-mode) output equals the ONNX model's corners.
    Raises ValueError naming the file when the graph is not an `rt` export
    of a known width."""
    net, arch, _ = kp_from_onnx(path)
    if arch != "rt":
        raise ValueError(f"{path}: not an rt model (train.arch = {arch!r})")
    return net


def kp_from_onnx(path: str) -> tuple[nn.Module, str, int]:
    """The keypoint net (any of `models.KEYPOINT_ARCHS`) whose eval-mode
    output equals the ONNX model's, with its arch and width. The width is
    the `train.width` metadata, or (rt exports before it) the stem's
    channels. Raises ValueError naming the file when the graph is not a
    keypoint export this code can rebuild."""
    import onnx
    from onnx import numpy_helper

    m = onnx.load(path)
    meta = {p.key: p.value for p in m.metadata_props}
    arch = meta.get("train.arch")
    if arch not in models.KEYPOINT_ARCHS:
        raise ValueError(f"{path}: not a keypoint model (train.arch = {arch!r}; known: {', '.join(models.KEYPOINT_ARCHS)})")
    inits = {t.name: numpy_helper.to_array(t) for t in m.graph.initializer}
    convs = [n for n in m.graph.node if n.op_type == "Conv"]
    if not convs or convs[0].input[1] not in inits:
        raise ValueError(f"{path}: no convolution weights found")
    if "train.width" in meta:
        try:
            width = int(meta["train.width"])
        except ValueError:
            raise ValueError(f"{path}: train.width = {meta['train.width']!r} is not an integer") from None
    elif arch == "rt":
        width = int(inits[convs[0].input[1]].shape[0])
    else:
        raise ValueError(f"{path}: {arch} export without train.width metadata")
    net = models.build(arch, width)
    _copy_convs(path, net, convs, inits)
    return net.eval(), arch, width


def _copy_convs(path: str, net: nn.Module, convs, inits) -> None:
    """Copy the ONNX Conv nodes' weights (in execution order) into `net`'s
    Conv2d modules, folded BatchNorms set to the identity."""
    order = _conv_order(net)
    if len(order) != len(convs):
        raise ValueError(f"{path}: {len(convs)} convolutions, {type(net).__name__} has {len(order)}")
    with torch.no_grad():
        for k, (node, (conv, bn)) in enumerate(zip(convs, order)):
            w = inits.get(node.input[1])
            b = inits.get(node.input[2]) if len(node.input) > 2 else None
            if w is None or tuple(w.shape) != tuple(conv.weight.shape):
                got = None if w is None else tuple(w.shape)
                raise ValueError(f"{path}: conv {k}: weight {got}, expected {tuple(conv.weight.shape)}")
            b = np.zeros(w.shape[0], np.float32) if b is None else b
            conv.weight.copy_(torch.from_numpy(np.array(w, dtype=np.float32)))
            if bn is not None:
                bn.weight.fill_(1.0)
                bn.bias.copy_(torch.from_numpy(np.array(b, dtype=np.float32)))
                bn.running_mean.zero_()
                bn.running_var.fill_(1.0 - bn.eps)
            elif conv.bias is not None:
                conv.bias.copy_(torch.from_numpy(np.array(b, dtype=np.float32)))
            else:
                raise ValueError(f"{path}: conv {k} has a bias but the network's conv has none and no BatchNorm")


def freeze_bn(net: nn.Module) -> None:
    """Put every BatchNorm in eval mode (running statistics fixed), as
    needed after `net.train()` when fine-tuning a folded network."""
    for mod in net.modules():
        if isinstance(mod, nn.BatchNorm2d):
            mod.eval()
