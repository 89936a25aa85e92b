#!/usr/bin/env bash
# Reproduces models/keypoints-rt.onnx from nothing but this repository:
#   bash train/reproduce-rt.sh [WORKDIR]       (default /tmp/ibvsd-rt; ~1 h on 2 CPU cores)
# Data: 2 x 3500 seeded renders (seeds 11, 12) in the `ibvsd dataset` format;
# training: the rt model, STEPS optimiser steps (the shipped run stopped on a
# wall-clock budget at that step count; the cosine schedule here follows steps);
# export with the ibvsd metadata and the reference pair of tests/onnx_trained.rs;
# evaluation on the held-out splits and on the frozen test set v1.
set -euo pipefail
cd "$(dirname "$0")/.."
W=${1:-/tmp/ibvsd-rt}
STEPS=${STEPS:-11000}
mkdir -p "$W"
cargo build -q -p ibvs-sim --example train_dataset
for s in 11 12; do
    [ -f "$W/g$s/labels.csv" ] || ./target/debug/examples/train_dataset --count 3500 --seed $s --out "$W/g$s"
done
[ -f "$W/v1/labels.csv" ] || ./target/debug/examples/train_dataset --testset sim/testsets/v1.json --out "$W/v1"
python3 -m train fit --arch rt --data "$W/g11,$W/g12" --list splits/train.txt --steps "$STEPS" \
    --batch 16 --lr 2e-3 --lr-schedule cosine --threads 1 --seed 1 --out "$W/run"
python3 -m train export --run "$W/run" --out "$W/keypoints-rt.onnx" --reference "$W/keypoints-rt.reference" \
    --reference-image "$W/v1/images/00000.png"
python3 -m train eval --model "$W/keypoints-rt.onnx" --data "$W/g11,$W/g12" --list splits/test.txt
python3 -m train eval --model "$W/keypoints-rt.onnx" --data "$W/v1"
