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
    # EfficientNet-Lite's ImageNet preprocessing: (p - 127) / 128.
    **{v: (1.0 / 255.0, (127.0 / 255.0,) * 3, (128.0 / 255.0,) * 3) for v in ("efflite0", "efflite1", "efflite2")},
}

# Heatmap keypoint nets: trained end to end by `fit_rt`, exported with the
# flip ensemble and the line refinement, fine-tunable from their ONNX file.
KEYPOINT_ARCHS = ("rt", "efflite0", "efflite1", "efflite2")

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


def cyclic_shifts() -> torch.Tensor:
    """[4,4] index table: row k is the corner order rotated by k."""
    return torch.stack([(torch.arange(4) + k) % 4 for k in range(4)], 0)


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
        self.register_buffer("shifts", cyclic_shifts(), persistent=False)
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


class LineRefine(nn.Module):
    """Sub-pixel refinement of four ordered corners on the image's edges,
    inside the exported graph (`--refine lines`, the export default).

    The tea bag is a quadrilateral with straight sides, so its corners are
    the intersections of four lines — the paper's own labelling idea
    (Canny edges, lines, intersections), used here after the network rather
    than instead of it. For each side (corner k to k+1) the grey image is
    sampled at `n` points along the predicted side and, across it, at `m`
    offsets within ±`reach` px; the strongest step of each profile
    (parabolic peak of the absolute difference) is an edge point. A line is
    fitted to them (weighted total least squares; points more than `clip`
    px from the fit are dropped and it is refitted `iters` times), and each
    corner becomes the intersection of its two sides' lines.

    Why: a corner estimate from a heatmap at stride 4 uses a few pixels
    near the corner; a fitted line uses the whole side. On fresh validation
    sets (not the test sets) it lowered the shipped ensemble's max
    per-corner MAE by a fifth to a quarter (see the model card).

    A corner keeps the network's estimate when one of its sides gave no
    line (below), its two lines are nearly parallel (|sin| < 0.2) or the
    intersection is more than `gate` px away from it: a side that lies on a distractor's edge or in deep shadow does
    not move a good corner far. Nothing here is learned; input `x` is the
    model's normalised image, `corners` [1,8] relative; returns [1,8]."""

    def __init__(
        self, n: int = 24, m: int = 13, reach: float = 3.0, t0: float = 0.15, gate: float = 4.0, clip: float = 1.0, iters: int = 2, min_step: float = 2.0 / 63.75, min_points: int = 8
    ):
        super().__init__()
        # min_step: the smallest step between samples 0.5 px apart that
        # counts as an edge, in the model's normalised units (2 grey
        # levels; x = (p/255 - 0.5)/0.25 makes one level 1/63.75). A side
        # with fewer than min_points such edge points is not fitted, and
        # its corners keep the network's estimate: flat or dark sides give
        # no line, and no argmax over noise decides a corner.
        self.min_step, self.min_points = min_step, min_points
        self.register_buffer("t", torch.linspace(t0, 1.0 - t0, n), persistent=False)
        self.register_buffer("o", torch.linspace(-reach, reach, m), persistent=False)
        self.register_buffer("px", torch.tensor([float(W), float(H)]), persistent=False)
        self.gate, self.clip, self.iters = gate, clip, iters

    def forward(self, x, corners):
        gray = x.mean(1, keepdim=True)
        c = corners.reshape(4, 2) * self.px
        p, q = c, c.roll(-1, 0)  # side k runs from corner k to corner k+1
        d = (q - p) / (q - p).norm(dim=-1, keepdim=True).clamp_min(1e-6)
        nrm = torch.stack([-d[:, 1], d[:, 0]], -1)
        base = p[:, None, :] + self.t[None, :, None] * (q - p)[:, None, :]  # [4,n,2]
        pts = base[:, :, None, :] + self.o[None, None, :, None] * nrm[:, None, None, :]
        # Continuous pixel convention: align_corners=False puts pixel i's
        # centre i + 0.5 at 2 (i + 0.5) / W - 1.
        grid = (pts / self.px * 2.0 - 1.0).reshape(1, 4, -1, 2)
        prof = F.grid_sample(gray, grid, mode="bilinear", padding_mode="border", align_corners=False)
        prof = prof.reshape(4, self.t.numel(), self.o.numel())
        step = prof[..., 1:] - prof[..., :-1]
        mag = step.abs()  # [4,n,m-1], at the midpoints of the offsets
        mid = 0.5 * (self.o[1:] + self.o[:-1])
        k = mag.argmax(-1, keepdim=True).clamp(1, mag.shape[-1] - 2)
        y0, ym, yp = mag.gather(-1, k), mag.gather(-1, k - 1), mag.gather(-1, k + 1)
        den = ym - 2.0 * y0 + yp
        curved = den.abs() > 1e-9  # a flat top has no parabola: keep the sample
        frac = torch.where(curved, 0.5 * (ym - yp) / torch.where(curved, den, torch.ones_like(den)), torch.zeros_like(den))
        off = mid[k.squeeze(-1)] + frac.clamp(-0.5, 0.5).squeeze(-1) * (self.o[1] - self.o[0])
        strength = y0.squeeze(-1)
        strength = strength * (strength > self.min_step).to(strength.dtype)
        fitted = (strength > 0).sum(-1) >= self.min_points  # [side]
        edge = base + off[..., None] * nrm[:, None, :]  # [4,n,2]
        wt = strength
        for it in range(self.iters + 1):
            mu = (wt[..., None] * edge).sum(1) / wt.sum(-1, keepdim=True).clamp_min(1e-9)
            z = edge - mu[:, None, :]
            cxx = (wt * z[..., 0] ** 2).sum(-1)
            cyy = (wt * z[..., 1] ** 2).sum(-1)
            cxy = (wt * z[..., 0] * z[..., 1]).sum(-1)
            ang = 0.5 * torch.atan2(2.0 * cxy, cxx - cyy)
            dirv = torch.stack([ang.cos(), ang.sin()], -1)
            if it < self.iters:
                res = (z * torch.stack([-dirv[:, 1], dirv[:, 0]], -1)[:, None, :]).sum(-1)
                wt = strength * (res.abs() < self.clip).to(strength.dtype)
        # Corner k is where side k-1 meets side k.
        a1, d1, a2, d2 = mu.roll(1, 0), dirv.roll(1, 0), mu, dirv
        cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
        diff = a2 - a1
        safe = torch.where(cross.abs() > 1e-3, cross, torch.ones_like(cross))
        s1 = (diff[:, 0] * d2[:, 1] - diff[:, 1] * d2[:, 0]) / safe
        meet = a1 + s1[:, None] * d1
        ok = (cross.abs() > 0.2) & ((meet - c).norm(dim=-1) < self.gate) & fitted & fitted.roll(1, 0)
        out = torch.where(ok[:, None], meet, c)
        return (out / self.px).reshape(1, 8)


# Order-rule margin (px) within which the refined positions, not the
# network, choose corner 1 (see `Refined`).
TIE_PX = 2.0


class Refined(nn.Module):
    """An exported model (corners, scores) followed by `LineRefine` and the
    contract's order rule near its ties.

    After refinement the corners are precise enough to decide the order
    where the network is least reliable: when another corner's u + v is
    below corner 1's by less than `tie_px` px (a quad turned ~45°), the
    labels are rotated to start at that corner (the contract: corner 1 has
    the smallest u + v). Farther from a tie the network's order stands, so
    a corner lost to a distractor cannot rotate the whole quad's labels.
    Measured on validation sets: with the network's own (unrefined)
    positions this rule made things worse; with refined ones it helps.
    The scores follow the corners."""

    def __init__(self, model: nn.Module, refine: nn.Module, tie_px: float = TIE_PX):
        super().__init__()
        self.model, self.refine, self.tie_px = model, refine, tie_px
        self.register_buffer("shifts", cyclic_shifts(), persistent=False)
        self.register_buffer("px", torch.tensor([float(W), float(H)]), persistent=False)

    def forward(self, x):
        corners, scores = self.model(x)
        pts = self.refine(x, corners).reshape(4, 2)
        s = (pts * self.px).sum(-1)  # u + v in px
        k = s.argmin()
        rotate = ((k == 1) | (k == 3)) & (s[0] - s[k] < self.tie_px)
        pick = self.shifts[torch.where(rotate, k, torch.zeros_like(k))]
        return pts[pick].reshape(1, 8), scores.reshape(4)[pick].reshape(1, 4)


def build(arch: str, width: int = 24) -> nn.Module:
    """The network of `arch`; `width` is RTNet's base width or the
    EfficientNet-Lite head's width."""
    if arch == "rt":
        return RTNet(width)
    if arch.startswith("efflite"):
        from .efflite import EffLiteKP

        return EffLiteKP(arch, width)
    if arch in ("vgg19-avg", "vgg19-max"):
        return VGGRegressor("avg" if arch.endswith("avg") else "max")
    raise ValueError(f"unknown arch {arch!r} (vgg19-avg, vgg19-max, {', '.join(KEYPOINT_ARCHS)})")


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
