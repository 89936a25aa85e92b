"""k-fold cross-validation (the paper's 7-fold, Fig. 9) and the pooling x
learning-rate ablation (Fig. 6-style validation curves)."""

from __future__ import annotations

import copy
import json
import os

import numpy as np

from . import data, fit, metrics, models


def run(a) -> dict:
    """Train on k-1 folds, test on the held-out fold, for every fold."""
    cfg = fit.default_cfg(a.arch)
    for k in ("epochs", "lr", "lr_schedule", "batch", "width"):
        if getattr(a, k, None) is not None:
            cfg[k] = getattr(a, k)
    cfg["steps"] = a.steps
    if a.no_aug:
        cfg["aug"], cfg["flips"] = 0.0, False
    folds = [data.read_list(a.data, f"splits/fold{i + 1}.txt") for i in range(a.folds)]
    if a.limit:
        folds = [f[: max(1, a.limit // a.folds)] for f in folds]
    files = [f for fold in folds for f in fold]
    ds = data.load(a.data, files=files)
    fold_of = np.concatenate([np.full(len(f), i) for i, f in enumerate(folds)])
    os.makedirs(a.out, exist_ok=True)
    imgs = data.images(ds, log=fit.log)
    feats = None
    if a.arch != "rt":
        base = fit.base_for(a.arch, a.weights, a.seed)
        feats = fit.vgg_features(base, imgs, fit.feature_cache_path(ds, a.arch, a.weights, a.seed))
    rows, results = [], []
    for k in range(a.folds):
        test = np.where(fold_of == k)[0]
        rest = np.where(fold_of != k)[0]
        tr_rel, va_rel = fit.split_val(len(rest), cfg["val_frac"], a.seed + k)
        tr, va = rest[tr_rel], rest[va_rel]
        out = os.path.join(a.out, f"fold{k + 1}")
        os.makedirs(out, exist_ok=True)
        fit.log(f"fold {k + 1}/{a.folds}: {len(tr)} train, {len(va)} val, {len(test)} test")
        if a.arch == "rt":
            aa = copy.copy(a)
            aa.out = out
            fit.fit_rt(aa, cfg, ds, out, imgs=imgs, val_idx=va, train_idx=tr)
            _, net, _ = fit.load_model(os.path.join(out, "best.pt"))
            pred = fit.predict_rt(net, imgs, test)
        else:
            head, curves = fit.fit_head(feats, ds.labels, tr, va, cfg, out, a.seed + k)
            fit.write_curves(out, curves)
            _, pred = fit.eval_head(head, feats, ds.labels, test)
        s = metrics.summary(pred, ds.labels[test])
        fit.log(f"fold {k + 1} test {metrics.format_summary(s)}")
        rows.append([k + 1, len(test)] + s["mae"] + [s["max_mae"]])
        results.append(s)
    header = ["fold", "n_test"] + [f"mae_{c}" for c in metrics.CORNERS] + ["max_mae"]
    mean = np.mean([r[2:7] for r in rows], axis=0)
    rows.append(["mean", sum(r[1] for r in rows)] + [float(v) for v in mean])
    metrics.write_csv(os.path.join(a.out, "kfold.csv"), header, rows)
    metrics.plot_bars(
        os.path.join(a.out, "kfold.png"),
        [f"fold {i + 1}" for i in range(a.folds)],
        np.array([r["mae"] for r in results]),
        list(metrics.CORNERS),
        "test MAE (relative)",
        f"{a.arch}: {a.folds}-fold per-corner test MAE",
    )
    res = {"arch": a.arch, "folds": results, "mean_mae": [float(v) for v in mean[:4]], "mean_max": float(mean[4])}
    with open(os.path.join(a.out, "kfold.json"), "w") as f:
        json.dump(res, f, indent=2)
    return res


def ablation(a) -> dict:
    """VGG-19 avg/max pooling x decaying/constant lr: validation curves of
    all four on the same images and the same validation split."""
    ds = data.load(a.data, a.list)
    if a.limit:
        ds = data.Dataset(ds.root, ds.files[: a.limit], ds.labels[: a.limit])
    imgs = data.images(ds, log=fit.log)
    tr, va = fit.split_val(len(ds), 0.1, a.seed)
    os.makedirs(a.out, exist_ok=True)
    series, rows, finals = {}, [], {}
    for pool in ("avg", "max"):
        arch = f"vgg19-{pool}"
        base = fit.base_for(arch, a.weights, a.seed)
        feats = fit.vgg_features(base, imgs, fit.feature_cache_path(ds, arch, a.weights, a.seed))
        for sched in ("decay", "constant"):
            cfg = dict(fit.default_cfg(arch), epochs=a.epochs, lr=a.lr, lr_schedule=sched, steps=None)
            head, curves = fit.fit_head(feats, ds.labels, tr, va, cfg, None, a.seed)
            name = f"{pool}-pool, {sched} lr"
            series[name] = ([c[0] for c in curves], [c[3] for c in curves])
            for c in curves:
                rows.append([pool, sched] + c)
            _, pred = fit.eval_head(head, feats, ds.labels, va)
            finals[name] = metrics.summary(pred, ds.labels[va])
            fit.log(f"{name}: best val {metrics.format_summary(finals[name])}")
    metrics.write_csv(os.path.join(a.out, "ablation.csv"), ["pool", "lr_schedule", "epoch", "step", "train_loss", "val_loss", "lr"], rows)
    metrics.plot_lines(os.path.join(a.out, "ablation.png"), series, "epoch", "validation MAE (relative)", "VGG-19 ablation: pooling x learning-rate schedule")
    res = {"n": len(ds), "epochs": a.epochs, "pretrained_base": bool(a.weights), "best_val": finals}
    with open(os.path.join(a.out, "ablation.json"), "w") as f:
        json.dump(res, f, indent=2)
    return res
