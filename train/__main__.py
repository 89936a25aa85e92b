"""`python -m train {fit,export,eval,kfold,ablation,latency,photos}` — see train/README.md."""

from __future__ import annotations

import argparse
import json
import sys


def add_fit_args(p, arch_required=True):
    p.add_argument("--arch", choices=["vgg19-avg", "vgg19-max", "rt", "efflite0", "efflite1", "efflite2"], required=arch_required)
    p.add_argument("--data", required=True, help="dataset directory (ibvsd dataset generate format)")
    p.add_argument("--list", help="file list (e.g. splits/train.txt, relative to --data)")
    p.add_argument("--epochs", type=int)
    p.add_argument("--steps", type=int, help="stop after this many optimiser steps in total")
    p.add_argument("--batch", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--lr-schedule", dest="lr_schedule", choices=["decay", "constant", "cosine"])
    p.add_argument("--width", type=int, help="rt: base channel width (default 24); efflite*: head width (default 32)")
    p.add_argument("--pretrained", choices=["imagenet", "none"], default="imagenet", help="efflite*: start the backbone from its ImageNet weights (default) or from scratch")
    p.add_argument("--resume", action="store_true", help="go on from RUN/last.pt (weights, optimiser, step); use a --steps budget")
    p.add_argument("--weights", help="vgg19-*: local ImageNet VGG-19 state dict (torchvision key names)")
    p.add_argument("--init", help="rt: start from this checkpoint (.pt) or exported model (.onnx, e.g. models/keypoints-rt.onnx)")
    p.add_argument("--no-aug", action="store_true", help="rt: no photometric augmentation, no flips")
    p.add_argument("--limit", type=int, help="use only the first N images of the list")
    p.add_argument("--max-minutes", dest="max_minutes", type=float, help="rt: stop after this wall time (the best epoch is kept)")
    p.add_argument("--checkpoint-steps", dest="checkpoint_steps", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m train", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("fit", help="train a model into a run directory")
    add_fit_args(p)
    p.add_argument("--out", required=True, help="run directory")

    p = sub.add_parser("export", help="export a run's best checkpoint to ONNX (checked against torch)")
    p.add_argument("--run", required=True, help="run directory or .pt checkpoint")
    p.add_argument("--out", required=True, help="model.onnx")
    p.add_argument("--reference", help="PREFIX: also write PREFIX.png (input) and PREFIX.json (torch outputs) for tests/it/onnx/trained.rs")
    p.add_argument("--reference-image", dest="reference_image", help="PNG to use as the reference input (default: a synthetic quad)")
    p.add_argument("--tta", choices=["flip4", "none"], default="flip4", help="rt: flip ensemble in the graph (flip4, default) or the bare network (none)")
    p.add_argument("--refine", choices=["lines", "none"], default="lines", help="rt: refine the corners on the image's edges and apply the order rule near its ties, in the graph (lines, default) or not (none)")

    p = sub.add_parser("eval", help="per-corner MAE of an ONNX model on a dataset list")
    p.add_argument("--model", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--list")
    p.add_argument("--limit", type=int)
    p.add_argument("--json", help="write the summary here")

    p = sub.add_parser("latency", help="median onnxruntime latency at 1x3x180x320")
    p.add_argument("models", nargs="+")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--runs", type=int, default=200)

    p = sub.add_parser("kfold", help="k-fold cross-validation (splits/fold*.txt)")
    add_fit_args(p)
    p.add_argument("--folds", type=int, default=7)
    p.add_argument("--out", required=True)

    p = sub.add_parser("ablation", help="max vs avg pool x constant vs decaying lr (VGG-19, cached features)")
    p.add_argument("--data", required=True)
    p.add_argument("--list")
    p.add_argument("--limit", type=int)
    p.add_argument("--epochs", type=int, default=300)
    p.add_argument("--lr", type=float, default=1e-5)
    p.add_argument("--weights")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", required=True)

    p = sub.add_parser("photos", help="build a photo bank (square crops of real photographs) for train_dataset --photos")
    p.add_argument("--out", required=True, help="bank folder")
    p.add_argument("--source", action="append", help="folder of photographs (repeatable; default: scikit-image's samples and the installed wallpapers)")
    p.add_argument("--crops", type=int, default=3, help="crops per photograph")
    p.add_argument("--seed", type=int, default=0)

    a = ap.parse_args(argv)
    if a.cmd == "photos":
        from . import photos

        print(json.dumps(photos.build(a.out, a.source, a.crops, a.seed), indent=2))
        return 0
    import torch

    torch.set_num_threads(getattr(a, "threads", 2))
    if a.cmd == "fit":
        from . import fit

        res = fit.run_fit(a)
    elif a.cmd == "export":
        from . import export

        res = export.export(a.run, a.out, a.reference, reference_image_path=a.reference_image, tta=a.tta, refine=a.refine)
    elif a.cmd == "eval":
        from . import evaluate, metrics

        res, _, _ = evaluate.evaluate(a.model, a.data, a.list, limit=a.limit)
        print(metrics.format_summary(res))
        for name, sub in res.get("subsets", {}).items():
            print(f"  {name:>14}: {metrics.format_summary(sub)}")
        if a.json:
            with open(a.json, "w") as f:
                json.dump(res, f, indent=2)
    elif a.cmd == "latency":
        from . import export

        res = [export.latency(m, a.threads, a.runs) for m in a.models]
    elif a.cmd == "kfold":
        from . import kfold

        res = kfold.run(a)
    elif a.cmd == "ablation":
        from . import kfold

        res = kfold.ablation(a)
    print(json.dumps(res, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
