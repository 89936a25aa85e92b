"""Training: the paper's VGG-19 regressor (frozen base, cached features,
Dense head) and the real-time heatmap model (end to end, augmented).

A run directory holds `config.json`, `curves.csv` / `curves.png` (training
and validation loss per epoch, the paper's Fig. 6), `last.pt` (written
every epoch and every `--checkpoint-steps`), `best.pt` (lowest validation
loss) and `val.json` (per-corner validation MAE of best.pt).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time

import numpy as np
import torch
import torch.nn.functional as F

from . import data, metrics, models


def log(msg: str):
    print(time.strftime("%H:%M:%S"), msg, flush=True)


def split_val(n: int, frac: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Seeded split of range(n) into (train, validation) indices."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(n)
    nv = max(1, int(round(n * frac))) if n > 1 and frac > 0 else 0
    return np.sort(perm[nv:]), np.sort(perm[:nv])


class LR:
    """lr(step) = lr0 * 0.95 ** (step / 2500) (`decay`, the paper's
    exponential decay, continuous like Keras' ExponentialDecay), constant,
    or cosine to 2% with a short warm-up (`cosine`, used for rt)."""

    def __init__(self, lr0: float, kind: str, total_steps: int, rate=0.95, every=2500):
        self.lr0, self.kind, self.total, self.rate, self.every = lr0, kind, max(1, total_steps), rate, every

    def __call__(self, step: int) -> float:
        if self.kind == "constant":
            return self.lr0
        if self.kind == "decay":
            return self.lr0 * self.rate ** (step / self.every)
        if self.kind == "cosine":
            warm = min(1.0, (step + 1) / max(1.0, min(200.0, self.total / 10)))
            t = min(1.0, step / self.total)
            return self.lr0 * warm * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * t)))
        raise ValueError(f"unknown lr schedule {self.kind!r}")


def default_cfg(arch: str) -> dict:
    if arch == "rt":
        return dict(epochs=30, batch=32, lr=2e-3, lr_schedule="cosine", val_frac=0.1, width=24, heat_weight=1e-3, aug=1.0, flips=True)
    if arch in models.KEYPOINT_ARCHS:
        # A pretrained backbone takes a smaller step than a net from scratch.
        return dict(epochs=30, batch=16, lr=1e-3, lr_schedule="cosine", val_frac=0.1, width=32, heat_weight=1e-3, aug=1.0, flips=True)
    return dict(epochs=300, batch=16, lr=1e-5, lr_schedule="decay", val_frac=0.1)


# ----------------------------------------------------------------------------
# VGG-19: frozen base, cached features


def vgg_features(base: models.VGG19Base, imgs: np.ndarray, cache_path: str | None, batch: int = 8) -> np.ndarray:
    """Base features of every image as float16 [N,512,5,10] (cached .npy)."""
    if cache_path and os.path.exists(cache_path):
        f = np.load(cache_path, mmap_mode="r")
        if f.shape[0] == len(imgs):
            return f
    scale, mean, std = models.PREPROCESS["vgg19-avg"]
    c, fh, fw = models.vgg_feature_shape()
    out = np.empty((len(imgs), c, fh, fw), np.float16)
    base.eval()
    t0 = time.time()
    with torch.no_grad():
        for i in range(0, len(imgs), batch):
            x = data.normalise(data.to_tensor(imgs[i : i + batch]), scale, mean, std)
            out[i : i + batch] = base(x).numpy().astype(np.float16)
            if (i // batch) % 25 == 0:
                log(f"features {i + len(x)}/{len(imgs)} ({(time.time() - t0) / (i + len(x)):.3f} s/img)")
    if cache_path:
        os.makedirs(os.path.dirname(cache_path), exist_ok=True)
        np.save(cache_path + ".tmp.npy", out)
        os.replace(cache_path + ".tmp.npy", cache_path)
    return out


def base_for(arch: str, weights: str | None, seed: int) -> models.VGG19Base:
    torch.manual_seed(seed)
    base = models.VGG19Base("avg" if arch.endswith("avg") else "max")
    if weights:
        n = models.load_vgg_weights(base, weights)
        log(f"loaded {n} VGG-19 tensors from {weights}")
    else:
        log("no --weights: the frozen VGG-19 base is randomly initialised (random features)")
    return base


def feature_cache_path(ds: data.Dataset, arch: str, weights: str | None, seed: int) -> str:
    wkey = "random%d" % seed
    if weights:
        st = os.stat(weights)
        wkey = hashlib.sha1(f"{os.path.abspath(weights)}:{st.st_size}:{st.st_mtime}".encode()).hexdigest()[:10]
    key = hashlib.sha1(("\n".join(ds.files) + arch + wkey).encode()).hexdigest()[:16]
    return os.path.join(ds.root, ".cache", f"vggfeat-{key}.npy")


def fit_head(feats: np.ndarray, y: np.ndarray, tr: np.ndarray, va: np.ndarray, cfg: dict, out: str | None, seed: int):
    """Train the Dense(8) head on cached features with L1 (MAE) loss."""
    torch.manual_seed(seed)
    head = models.VGGHead()
    opt = torch.optim.Adam(head.parameters(), lr=cfg["lr"])
    steps_per_epoch = math.ceil(len(tr) / cfg["batch"])
    total = cfg.get("steps") or cfg["epochs"] * steps_per_epoch
    sched = LR(cfg["lr"], cfg["lr_schedule"], total)
    yt = torch.from_numpy(y)
    rng = np.random.default_rng(seed)
    curves, step, best = [], 0, (float("inf"), None)
    epoch = 0
    while step < total:
        epoch += 1
        head.train()
        perm = rng.permutation(tr)
        tl, tn = 0.0, 0
        for i in range(0, len(perm), cfg["batch"]):
            if step >= total:
                break
            ix = np.sort(perm[i : i + cfg["batch"]])
            x = torch.from_numpy(np.asarray(feats[ix], dtype=np.float32))
            for gr in opt.param_groups:
                gr["lr"] = sched(step)
            loss = F.l1_loss(head(x), yt[ix])
            opt.zero_grad()
            loss.backward()
            opt.step()
            tl += loss.item() * len(ix)
            tn += len(ix)
            step += 1
        vl, pred = eval_head(head, feats, y, va)
        curves.append([epoch, step, tl / max(tn, 1), vl, sched(step)])
        if vl < best[0]:
            best = (vl, {k: v.clone() for k, v in head.state_dict().items()})
    if best[1] is not None:
        head.load_state_dict(best[1])
    return head, curves


def eval_head(head, feats, y, idx, batch=256):
    head.eval()
    if len(idx) == 0:
        return float("nan"), np.zeros((0, 8), np.float32)
    preds = []
    with torch.no_grad():
        for i in range(0, len(idx), batch):
            ix = idx[i : i + batch]
            preds.append(head(torch.from_numpy(np.asarray(feats[ix], dtype=np.float32))).numpy())
    p = np.concatenate(preds)
    return float(np.abs(p - y[idx]).mean()), p


def fit_vgg(args, cfg, ds: data.Dataset, out: str) -> dict:
    imgs = data.images(ds, log=log)
    base = base_for(args.arch, args.weights, args.seed)
    feats = vgg_features(base, imgs, feature_cache_path(ds, args.arch, args.weights, args.seed))
    tr, va = split_val(len(ds), cfg["val_frac"], args.seed)
    head, curves = fit_head(feats, ds.labels, tr, va, cfg, out, args.seed)
    model = models.VGGRegressor("avg" if args.arch.endswith("avg") else "max")
    model.base.load_state_dict(base.state_dict())
    model.head.load_state_dict(head.state_dict())
    _, pred = eval_head(head, feats, ds.labels, va)
    val = metrics.summary(pred, ds.labels[va]) if len(va) else None
    save_ckpt(os.path.join(out, "best.pt"), args.arch, cfg, model, extra={"pretrained_base": bool(args.weights)})
    return finish(out, args.arch, curves, val)


# ----------------------------------------------------------------------------
# Real-time model


def heat_target_loss(heat: torch.Tensor, y: torch.Tensor, sigma_cells: float = 1.0) -> torch.Tensor:
    """Cross-entropy of the heatmap softmax against a Gaussian at the true
    corner (a small auxiliary term that speeds up early training; its
    optimum has the true corner as mean, so it does not bias the estimate)."""
    n, k, h, w = heat.shape
    pts = y.reshape(n, k, 2)
    xs = (torch.arange(w, dtype=heat.dtype) + 0.5) / w
    ys = (torch.arange(h, dtype=heat.dtype) + 0.5) / h
    gx = -(((xs.view(1, 1, 1, w) - pts[..., 0].view(n, k, 1, 1)) * w) ** 2) / (2 * sigma_cells**2)
    gy = -(((ys.view(1, 1, h, 1) - pts[..., 1].view(n, k, 1, 1)) * h) ** 2) / (2 * sigma_cells**2)
    t = F.softmax((gx + gy).reshape(n, k, h * w), -1)
    logp = F.log_softmax(heat.reshape(n, k, h * w).float(), -1)
    return -(t * logp).sum(-1).mean()


# Weight of the flat-heatmap term on frames without a tea bag.
EMPTY_WEIGHT = 0.01


def keypoint_loss(pred, heat, y, cfg) -> tuple[torch.Tensor, torch.Tensor]:
    """(loss, L1 on the frames with a tea bag). Frames without one (all-NaN
    labels) pull each heatmap towards uniform: cross-entropy of its softmax
    to the flat distribution, minimal for a flat map, whose spread makes the
    exported `scores` ~0, so the detector answers "not found" there instead
    of locking onto a look-alike."""
    bag = torch.isfinite(y).all(1)
    zero = pred.sum() * 0.0
    if bag.any():
        l1 = F.l1_loss(pred[bag], y[bag])
        loss = l1 + cfg["heat_weight"] * heat_target_loss(heat[bag], y[bag]) if cfg["heat_weight"] > 0 else l1
    else:
        l1 = loss = zero
    if (~bag).any():
        h = heat[~bag]
        n, k = h.shape[:2]
        flat = -F.log_softmax(h.reshape(n, k, -1).float(), -1).mean(-1).mean()
        loss = loss + EMPTY_WEIGHT * flat
    return loss, l1


def predict_rt(net, imgs: np.ndarray, idx=None, batch=64, arch: str = "rt") -> np.ndarray:
    scale, mean, std = models.PREPROCESS[arch]
    idx = np.arange(len(imgs)) if idx is None else idx
    net.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(idx), batch):
            x = data.normalise(data.to_tensor(imgs[idx[i : i + batch]]), scale, mean, std)
            out.append(net(x).numpy())
    return np.concatenate(out) if out else np.zeros((0, 8), np.float32)


def fit_rt(args, cfg, ds: data.Dataset, out: str, imgs: np.ndarray | None = None, val_idx=None, train_idx=None) -> dict:
    torch.manual_seed(args.seed)
    g = torch.Generator().manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    if imgs is None:
        imgs = data.images(ds, log=log)
    if train_idx is None:
        train_idx, val_idx = split_val(len(ds), cfg["val_frac"], args.seed)
    arch = args.arch
    net, bn_folded = init_keypoint_net(args, cfg)
    net = net.to(memory_format=torch.channels_last)
    scale, mean, std = models.PREPROCESS[arch]
    opt = torch.optim.AdamW(net.parameters(), lr=cfg["lr"], weight_decay=1e-4)
    spe = math.ceil(len(train_idx) / cfg["batch"])
    total = cfg.get("steps") or cfg["epochs"] * spe
    sched = LR(cfg["lr"], cfg["lr_schedule"], total)
    y_all = torch.from_numpy(ds.labels)
    deadline = time.time() + 60 * args.max_minutes if args.max_minutes else None
    curves, step, epoch = [], 0, 0
    best = float("inf")
    if getattr(args, "resume", False):
        step, epoch, curves, best = resume(out, net, opt, rng)
    t0 = time.time()
    step0 = step
    stop = False
    log(f"{arch}: {models.count_params(net)} params, {len(train_idx)} train / {len(val_idx)} val images, {total} steps")
    while step < total and not stop:
        epoch += 1
        net.train()
        if bn_folded:
            from . import onnx_weights

            onnx_weights.freeze_bn(net)
        perm = rng.permutation(train_idx)
        tl, tn = 0.0, 0
        for i in range(0, len(perm), cfg["batch"]):
            if step >= total:
                break
            if deadline and time.time() > deadline:
                log("time budget reached: stopping after this epoch's evaluation")
                stop = True
                break
            ix = np.sort(perm[i : i + cfg["batch"]])
            x = data.to_tensor(imgs[ix])
            y = y_all[ix]
            if cfg["flips"]:
                x, y = data.random_flips(x, y, g)
            if cfg["aug"] > 0:
                x = data.photometric(x, g, cfg["aug"])
            x = data.normalise(x, scale, mean, std).contiguous(memory_format=torch.channels_last)
            if deadline:  # the schedule follows the time budget when one is set
                frac = max(step / total, (time.time() - t0) / (deadline - t0))
                lr_now = sched(int(frac * total))
            else:
                lr_now = sched(step)
            for gr in opt.param_groups:
                gr["lr"] = lr_now
            pred, heat, _ = net.forward_all(x)
            loss, l1 = keypoint_loss(pred, heat, y, cfg)
            opt.zero_grad()
            loss.backward()
            opt.step()
            nb = int(torch.isfinite(y).all(1).sum())
            tl += l1.item() * nb
            tn += nb
            step += 1
            if step % 50 == 0:
                log(f"epoch {epoch} step {step}/{total} train L1 {tl / tn:.5f} lr {lr_now:.2e} ({(time.time() - t0) / (step - step0):.2f} s/step)")
            if args.checkpoint_steps and step % args.checkpoint_steps == 0:
                save_last(out, arch, cfg, net, opt, rng, step, epoch, curves, best)
        vb = val_idx[data.has_bag(ds.labels[val_idx])]
        pv = predict_rt(net, imgs, vb, arch=arch)
        vs = metrics.summary(pv, ds.labels[vb]) if len(vb) else None
        vl = float(np.abs(pv - ds.labels[vb]).mean()) if len(vb) else float("nan")
        curves.append([epoch, step, tl / max(tn, 1), vl, sched(step)])
        write_curves(out, curves)
        if not (vl >= best):  # also true for NaN-free first epoch
            best = vl
            save_ckpt(os.path.join(out, "best.pt"), arch, cfg, net, extra={"step": step, "epoch": epoch, "val": vs})
        save_last(out, arch, cfg, net, opt, rng, step, epoch, curves, best)
        if vs:
            log(f"epoch {epoch} val {metrics.format_summary(vs)}")
    ck = torch.load(os.path.join(out, "best.pt"), map_location="cpu", weights_only=False)
    net.load_state_dict(ck["model"])
    vb = val_idx[data.has_bag(ds.labels[val_idx])]
    pv = predict_rt(net, imgs, vb, arch=arch)
    val = metrics.summary(pv, ds.labels[vb]) if len(vb) else None
    res = finish(out, arch, curves, val)
    res["train_seconds"] = time.time() - t0
    return res


def init_keypoint_net(args, cfg) -> tuple[torch.nn.Module, bool]:
    """The network `fit` starts from, and whether its BatchNorms are folded
    (then frozen): an exported ONNX (`--init FILE.onnx`), a checkpoint
    (`--init FILE.pt`), or a fresh net; a fresh EfficientNet-Lite gets its
    ImageNet backbone unless `--pretrained none`."""
    arch = args.arch
    net = models.build(arch, cfg["width"])
    if args.init and args.init.endswith(".onnx"):
        # Fine-tune an exported model: its BatchNorms are folded into the
        # convolutions, so they stay frozen (see train/onnx_weights.py).
        from . import onnx_weights

        src, src_arch, width = onnx_weights.kp_from_onnx(args.init)
        if src_arch != arch or width != cfg["width"]:
            raise SystemExit(f"{args.init}: {src_arch} of width {width}, but --arch {arch} --width {cfg['width']} was asked for")
        net.load_state_dict(src.state_dict())
        cfg["bn_folded"] = True
        log(f"initialised from {args.init} (folded BatchNorms frozen)")
        return net, True
    if args.init:
        ck = torch.load(args.init, map_location="cpu", weights_only=False)
        net.load_state_dict(ck["model"])
        bn_folded = bool(ck.get("cfg", {}).get("bn_folded"))
        if bn_folded:
            cfg["bn_folded"] = True
        log(f"initialised from {args.init}")
        return net, bn_folded
    if arch.startswith("efflite") and getattr(args, "pretrained", "imagenet") == "imagenet":
        from . import efflite

        n = efflite.load_imagenet(net)
        cfg["pretrained"] = "imagenet"
        log(f"{arch}: {n} ImageNet backbone tensors loaded")
    return net, False


def save_last(out, arch, cfg, net, opt, rng, step, epoch, curves, best):
    """`last.pt` with everything `--resume` needs to go on where this left
    off: weights, optimiser state, the shuffling RNG, step, epoch, curves."""
    save_ckpt(
        os.path.join(out, "last.pt"),
        arch,
        cfg,
        net,
        extra={"step": step, "epoch": epoch, "opt": opt.state_dict(), "rng": rng.bit_generator.state, "curves": curves, "best": best},
    )


def resume(out, net, opt, rng) -> tuple[int, int, list, float]:
    """Load `out/last.pt` (written by `save_last`) into `net`, `opt` and
    `rng`; returns (step, epoch, curves, best validation loss). An epoch
    cut short goes on as a new epoch (a fresh shuffle) from the saved step.
    Resume a run with a step budget (`--steps`): a `--max-minutes` schedule
    restarts its clock."""
    path = os.path.join(out, "last.pt")
    if not os.path.exists(path):
        raise SystemExit(f"--resume: {path} does not exist (run fit without --resume first)")
    ck = torch.load(path, map_location="cpu", weights_only=False)
    net.load_state_dict(ck["model"])
    if "opt" in ck:
        opt.load_state_dict(ck["opt"])
    if "rng" in ck:
        rng.bit_generator.state = ck["rng"]
    curves = ck.get("curves", [])
    epoch = curves[-1][0] if curves else 0
    step = int(ck.get("step", 0))
    log(f"resumed from {path} at step {step} (after epoch {epoch})")
    return step, epoch, curves, ck.get("best", float("inf"))


# ----------------------------------------------------------------------------


def save_ckpt(path, arch, cfg, model, extra=None):
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    torch.save({"arch": arch, "cfg": cfg, "model": model.state_dict(), **(extra or {})}, tmp)
    os.replace(tmp, path)


def load_model(path: str):
    ck = torch.load(path, map_location="cpu", weights_only=False)
    arch = ck["arch"]
    m = models.build(arch, ck["cfg"].get("width", 24))
    m.load_state_dict(ck["model"])
    m.eval()
    return arch, m, ck


def write_curves(out, curves):
    metrics.write_csv(os.path.join(out, "curves.csv"), ["epoch", "step", "train_loss", "val_loss", "lr"], curves)
    if curves:
        ep = [c[0] for c in curves]
        metrics.plot_lines(
            os.path.join(out, "curves.png"),
            {"training": (ep, [c[2] for c in curves]), "validation": (ep, [c[3] for c in curves])},
            "epoch",
            "MAE loss (relative)",
            "learning curves",
        )


def finish(out, arch, curves, val):
    write_curves(out, curves)
    res = {"arch": arch, "epochs": len(curves), "steps": curves[-1][1] if curves else 0, "val": val}
    with open(os.path.join(out, "val.json"), "w") as f:
        json.dump(res, f, indent=2)
    if val:
        log(f"{arch} best validation: {metrics.format_summary(val)}")
    return res


def run_fit(args) -> dict:
    torch.set_num_threads(args.threads)
    cfg = default_cfg(args.arch)
    for k in ("epochs", "lr", "lr_schedule", "batch", "width"):
        v = getattr(args, k, None)
        if v is not None:
            cfg[k] = v
    cfg["steps"] = args.steps
    if args.no_aug:
        cfg["aug"], cfg["flips"] = 0.0, False
    os.makedirs(args.out, exist_ok=True)
    ds = data.load_many(args.data, args.list)
    if args.limit:
        ds = data.Dataset(ds.root, ds.files[: args.limit], ds.labels[: args.limit])
    with open(os.path.join(args.out, "config.json"), "w") as f:
        json.dump({"arch": args.arch, "data": os.path.abspath(args.data), "list": args.list, "n": len(ds), "seed": args.seed, "weights": args.weights, **cfg}, f, indent=2)
    if args.arch in models.KEYPOINT_ARCHS:
        return fit_rt(args, cfg, ds, args.out)
    return fit_vgg(args, cfg, ds, args.out)
