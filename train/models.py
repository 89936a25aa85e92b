"""Network definitions: the paper's VGG-19 regressor and the real-time
heatmap model.

Both take a float32 NCHW RGB tensor already normalised with the model's
`Preprocess` (see `PREPROCESS`) and return relative corner coordinates
x1,y1,...,x4,y4 in TL,TR,BR,BL order (DESIGN.md "Corners").
"""

from __future__ import annotations

import torch
from torch import nn
import torch.nn.functional as F

H, W = 180, 320

# Preprocessing written to the ONNX metadata (x = (p*scale - mean)/std).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
PREPROCESS = {
    "vgg19-avg": (1.0 / 255.0, IMAGENET_MEAN, IMAGENET_STD),
    "vgg19-max": (1.0 / 255.0, IMAGENET_MEAN, IMAGENET_STD),
    "rt": (1.0 / 255.0, (0.5, 0.5, 0.5), (0.25, 0.25, 0.25)),
}

# torchvision's VGG-19 "E" configuration: channel counts, "M" = pooling.
VGG19_CFG = [64, 64, "M", 128, 128, "M", 256, 256, 256, 256, "M", 512, 512, 512, 512, "M", 512, 512, 512, 512, "M"]


class VGG19Base(nn.Module):
    """VGG-19 convolutional base with torchvision's module indices
    (`features.N.weight`), so an ImageNet state dict loads unchanged.
    `pool='avg'` is the paper's modification (max-pool -> average-pool)."""

    def __init__(self, pool: str = "avg"):
        super().__init__()
        layers: list[nn.Module] = []
        cin = 3
        for v in VGG19_CFG:
            if v == "M":
                layers.append(nn.AvgPool2d(2, 2) if pool == "avg" else nn.MaxPool2d(2, 2))
            else:
                layers += [nn.Conv2d(cin, v, 3, padding=1), nn.ReLU(inplace=True)]
                cin = v
        self.features = nn.Sequential(*layers)

    def forward(self, x):
        return self.features(x)


def vgg_feature_shape(h: int = H, w: int = W) -> tuple[int, int, int]:
    """Output of the conv base: 5 poolings floor-divide by 32 -> 512x5x10."""
    for _ in range(5):
        h, w = h // 2, w // 2
    return 512, h, w


class VGGHead(nn.Module):
    """Flatten 5x10x512 -> Dense(8), linear (the paper's head)."""

    def __init__(self, h: int = H, w: int = W):
        super().__init__()
        c, fh, fw = vgg_feature_shape(h, w)
        self.fc = nn.Linear(c * fh * fw, 8)
        nn.init.zeros_(self.fc.weight)
        with torch.no_grad():
            self.fc.bias.copy_(torch.tensor([0.3, 0.3, 0.7, 0.3, 0.7, 0.7, 0.3, 0.7]))

    def forward(self, f):
        return self.fc(torch.flatten(f, 1))


class VGGRegressor(nn.Module):
    """Frozen conv base + trainable head, as one module for export."""

    def __init__(self, pool: str = "avg"):
        super().__init__()
        self.base = VGG19Base(pool)
        self.head = VGGHead()
        for p in self.base.parameters():
            p.requires_grad_(False)

    def forward(self, x):
        return self.head(self.base(x))


def load_vgg_weights(base: VGG19Base, path: str) -> int:
    """Load torchvision-named VGG-19 weights (`features.N.weight/bias`);
    classifier keys are ignored. Returns the number of tensors loaded."""
    sd = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(sd, dict) and "state_dict" in sd:
        sd = sd["state_dict"]
    feats = {k: v for k, v in sd.items() if k.startswith("features.")}
    missing, unexpected = base.load_state_dict(feats, strict=False)
    if missing:
        raise ValueError(f"{path}: VGG-19 weights lack {missing[:4]}... ({len(missing)} missing)")
    return len(feats)


# ----------------------------------------------------------------------------
# Real-time model


def conv_bn(cin, cout, k=3, s=1, groups=1):
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, s, padding=k // 2, groups=groups, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class SepBlock(nn.Module):
    """Depthwise 3x3 + pointwise 1x1 (MobileNet-v1 block), residual when the
    shape is kept."""

    def __init__(self, cin, cout, s=1):
        super().__init__()
        self.dw = conv_bn(cin, cin, 3, s, groups=cin)
        self.pw = conv_bn(cin, cout, 1)
        self.res = s == 1 and cin == cout

    def forward(self, x):
        y = self.pw(self.dw(x))
        return x + y if self.res else y


def soft_argmax(heat: torch.Tensor, out_h: int = H, out_w: int = W) -> tuple[torch.Tensor, torch.Tensor]:
    """Spatial soft-argmax of heatmaps [N,K,h,w] -> relative (x, y) [N,K,2]
    and the peak probability [N,K].

    Cell (i, j) of an h x w map covers image rows [i*H/h, (i+1)*H/h): its
    centre in relative coordinates is (j + 0.5)/w, (i + 0.5)/h — the
    continuous-pixel convention of DESIGN.md at the map's resolution."""
    n, k, h, w = heat.shape
    p = F.softmax(heat.reshape(n, k, h * w), dim=-1).reshape(n, k, h, w)
    xs = (torch.arange(w, dtype=heat.dtype, device=heat.device) + 0.5) / w
    ys = (torch.arange(h, dtype=heat.dtype, device=heat.device) + 0.5) / h
    x = (p.sum(2) * xs).sum(-1)
    y = (p.sum(3) * ys).sum(-1)
    return torch.stack([x, y], -1), p.reshape(n, k, h * w).amax(-1)


class RTNet(nn.Module):
    """Compact keypoint net (~40k parameters, ~19 M MAC at 180x320).

    A 4x4 stride-4 patch stem (one cheap pass over the full-resolution
    image), depthwise-separable blocks down to stride 32 for context — which
    corner is TL depends on the whole quad — and a top-down path (FPN-like,
    bilinear upsampling + 1x1 laterals) back to stride 4, where 4 heatmaps
    (one per ordered corner) are turned into coordinates by a spatial
    soft-argmax inside the graph. The loss is on the coordinates."""

    def __init__(self, width: int = 24):
        super().__init__()
        c1, c2, c3, c4 = width, 2 * width, (8 * width) // 3, 4 * width
        self.stem = nn.Sequential(nn.Conv2d(3, c1, 4, 4, bias=False), nn.BatchNorm2d(c1), nn.ReLU(inplace=True))
        self.s4 = SepBlock(c1, c1)
        self.s8 = nn.Sequential(SepBlock(c1, c2, 2), SepBlock(c2, c2))
        self.s16 = nn.Sequential(SepBlock(c2, c3, 2), SepBlock(c3, c3))
        self.s32 = nn.Sequential(SepBlock(c3, c4, 2), SepBlock(c4, c4))
        self.top32 = nn.Conv2d(c4, c1, 1)
        self.lat16 = nn.Conv2d(c3, c1, 1)
        self.lat8 = nn.Conv2d(c2, c1, 1)
        self.head = nn.Sequential(SepBlock(c1, c1), nn.Conv2d(c1, 4, 1))

    def heatmaps(self, x):
        f4 = self.s4(self.stem(x))
        f8 = self.s8(f4)
        f16 = self.s16(f8)
        f32 = self.s32(f16)

        def up(t, ref):
            return F.interpolate(t, size=ref.shape[-2:], mode="bilinear", align_corners=False)

        t = F.relu(up(self.top32(f32), f16) + self.lat16(f16))
        t = F.relu(up(t, f8) + self.lat8(f8))
        t = F.relu(up(t, f4) + f4)
        return self.head(t)

    def forward_all(self, x):
        heat = self.heatmaps(x)
        xy, peak = soft_argmax(heat)
        return xy.reshape(x.shape[0], 8), heat, xy

    def forward(self, x):
        return self.forward_all(x)[0]


# Heatmap spread (px, sqrt of the x and y variances summed) at which the score
# is 1/e. Trained maps are ~4-6 px wide (the auxiliary target is a 1-cell
# Gaussian): score ~0.9; the daemon's default threshold 0.5 is a spread of
# ~13 px (e.g. two candidate peaks); a flat map scores ~0.


SCORE_SPREAD_PX = 16.0


class RTExport(nn.Module):
    """RTNet with both contract outputs: corners [1,8] and scores [1,4]
    (from the spread of each heatmap: exp(-(std_px / 16)^2), 1 for a sharp
    peak)."""

    def __init__(self, net: RTNet):
        super().__init__()
        self.net = net

    def forward(self, x):
        heat = self.net.heatmaps(x)
        n, k, h, w = heat.shape
        p = F.softmax(heat.reshape(n, k, h * w), dim=-1).reshape(n, k, h, w)
        xs = (torch.arange(w, dtype=heat.dtype) + 0.5) / w
        ys = (torch.arange(h, dtype=heat.dtype) + 0.5) / h
        px, py = p.sum(2), p.sum(3)
        x = (px * xs).sum(-1)
        y = (py * ys).sum(-1)
        vx = (px * (xs - x.unsqueeze(-1)) ** 2).sum(-1) * (W * W)
        vy = (py * (ys - y.unsqueeze(-1)) ** 2).sum(-1) * (H * H)
        std_px = torch.sqrt(vx + vy + 1e-12)
        scores = torch.exp(-((std_px / SCORE_SPREAD_PX) ** 2))
        corners = torch.stack([x, y], -1).reshape(n, 8)
        return corners, scores


class FlipEnsemble(nn.Module):
    """Test-time flip ensemble inside the exported graph: the image, its
    horizontal and vertical mirror and its 180° rotation go through the
    network as one batch of 4; each view's corners are mapped back to the
    original image (a mirror reverses the clockwise order, so those views are
    reversed), cyclically aligned to the unflipped view's corners (the
    contract's first-corner rule can pick another corner after a flip for a
    rotated quad), and combined by the per-coordinate median (mean of the
    middle two of four).

    Why: the four views' errors are partly independent (the network is not
    exactly equivariant), so the median removes much of a single view's
    error; on the frozen test set v1 it cut the shipped model's max
    per-corner MAE from 0.0068 to 0.0058 at 4x the compute (still far
    above the daemon's speed floor).

    `scores`: the views' mean heatmap score times exp(-(d / 16 px)^2), d
    the RMS distance (px) of the four views' corners from the median, so
    views that disagree (e.g. one locked onto a distractor) lower the score
    with the same 16 px scale as a spread-out heatmap."""

    def __init__(self, single: nn.Module):
        super().__init__()
        self.single = single
        # Constants of the graph (buffers, so tracing records them once).
        # View v mirrors u when mirror_u[v] = 1 and v when mirror_v[v] = 1.
        self.register_buffer("mirror_u", torch.tensor([[0.0], [1.0], [0.0], [1.0]]), persistent=False)
        self.register_buffer("mirror_v", torch.tensor([[0.0], [0.0], [1.0], [1.0]]), persistent=False)
        # A mirror lists the corners counter-clockwise: reverse, keep the first.
        self.register_buffer("reverse", torch.tensor([0, 3, 2, 1]), persistent=False)
        # shifts[k] = the corner order rotated by k.
        self.register_buffer("shifts", torch.stack([(torch.arange(4) + k) % 4 for k in range(4)], 0), persistent=False)
        self.register_buffer("px", torch.tensor([float(W), float(H)]), persistent=False)

    def forward(self, x):
        views = torch.cat([x, x.flip(-1), x.flip(-2), x.flip(-1).flip(-2)], 0)
        corners, scores = self.single(views)
        pts = corners.reshape(4, 4, 2)
        ux, uy = self.mirror_u, self.mirror_v
        pts = torch.stack([ux + (1.0 - 2.0 * ux) * pts[..., 0], uy + (1.0 - 2.0 * uy) * pts[..., 1]], -1)
        rev = self.reverse
        pts = torch.stack([pts[0], pts[1][rev], pts[2][rev], pts[3]], 0)
        sc = torch.stack([scores[0], scores[1][rev], scores[2][rev], scores[3]], 0)
        # Cyclic shift of each view that best matches view 0 (pixel L1).
        rolled = pts[:, self.shifts]  # [view, shift, corner, 2]
        cost = ((rolled - pts[0]) * self.px).abs().sum((-1, -2))  # [view, shift]
        pick = self.shifts[cost.argmin(-1)]  # [view, corner]
        aligned = torch.gather(pts, 1, pick.unsqueeze(-1).expand(4, 4, 2))
        sc = torch.gather(sc, 1, pick)
        srt = aligned.sort(0).values
        med = 0.5 * (srt[1] + srt[2])  # [corner, 2]
        d2 = (((aligned - med) * self.px) ** 2).sum(-1).mean(0)  # [corner]
        out_scores = sc.mean(0) * torch.exp(-d2 / (SCORE_SPREAD_PX**2))
        return med.reshape(1, 8), out_scores.reshape(1, 4)


def build(arch: str, width: int = 24) -> nn.Module:
    if arch == "rt":
        return RTNet(width)
    if arch in ("vgg19-avg", "vgg19-max"):
        return VGGRegressor("avg" if arch.endswith("avg") else "max")
    raise ValueError(f"unknown arch {arch!r} (vgg19-avg, vgg19-max, rt)")


def count_params(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


def conv_macs(m: nn.Module, shape=(1, 3, H, W)) -> int:
    """Multiply-accumulates of the Conv2d/Linear layers for one input."""
    total = 0

    def hook(mod, inp, out):
        nonlocal total
        if isinstance(mod, nn.Conv2d):
            kh, kw = mod.kernel_size
            total += out.numel() * (mod.in_channels // mod.groups) * kh * kw
        elif isinstance(mod, nn.Linear):
            total += out.numel() * mod.in_features

    hs = [x.register_forward_hook(hook) for x in m.modules() if isinstance(x, (nn.Conv2d, nn.Linear))]
    was = m.training
    m.eval()
    with torch.no_grad():
        m(torch.zeros(shape))
    m.train(was)
    for h in hs:
        h.remove()
    return total
