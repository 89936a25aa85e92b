#!/usr/bin/env bash
# Reproduce the renderer-v4 keypoint model (models/keypoints-rt.onnx after
# issue 14) and its candidate table: data, both candidates, export, choice
# on the validation sets, and the one evaluation on the frozen test set v2.
#
#   bash train/reproduce-v4.sh [WORKDIR] [MINUTES]
#
# MINUTES (default 55, the budget of the runs in models/MODEL_CARD.md) is each candidate's training budget; the runs
# checkpoint every 200 steps and `fit --resume` continues one that was cut
# off (give it a --steps budget then). On 2 CPU cores expect MINUTES per
# candidate plus ~20 min of rendering and evaluation; on a GPU machine
# copy WORKDIR/t41 and run the two `fit` lines there.
#
# Sets (seeds never used elsewhere):
#   t41, t44  3,000 training images each, training families, 10 % without
#        a tea bag (their 10 % validation split chose each run's checkpoint)
#   w42  400 validation images, training families (compare candidates)
#   x43  300 validation images, held-out families, new seeds (compare
#        candidates and export options)
#   v2   the frozen test set (sim/testsets/v2.json), evaluated once, last
set -euo pipefail
cd "$(dirname "$0")/.."
W=${1:-work-v4}
MIN=${2:-55}
mkdir -p "$W"
cargo build --release -p ibvs-sim --example train_dataset
TD=target/release/examples/train_dataset
[ -d "$W/t41" ] || nice -n 19 $TD --look train --empty-share 0.1 --count 3000 --seed 41 --out "$W/t41"
[ -d "$W/t44" ] || nice -n 19 $TD --look train --empty-share 0.1 --count 3000 --seed 44 --out "$W/t44"
[ -d "$W/w42" ] || nice -n 19 $TD --look train --empty-share 0.1 --count 400 --seed 42 --out "$W/w42"
[ -d "$W/x43" ] || nice -n 19 $TD --look held-out-all --empty-share 0.1 --count 300 --seed 43 --out "$W/x43"
[ -d "$W/v1" ] || $TD --testset sim/testsets/v1.json --out "$W/v1"
[ -d "$W/v2" ] || $TD --testset sim/testsets/v2.json --out "$W/v2"
# The renderer-v3 model this fine-tunes: the one shipped before issue 14.
git show 896f1fb:models/keypoints-rt.onnx >"$W/stage5.onnx"

# The image caches of a set list are written once: start the second run
# after the first has decoded them.
# Candidate A: RTNet, fine-tuned from the v3 model on v4 data.
nice -n 19 python3 -m train fit --arch rt --init "$W/stage5.onnx" --data "$W/t41,$W/t44" --list splits/train.txt \
    --lr 1e-3 --batch 16 --max-minutes "$MIN" --threads 1 --seed 41 --out "$W/rt" &
until ls "$W"/t41/.cache/img-*.npy 2>/dev/null | grep -vq tmp; do sleep 5; done
# Candidate B: EfficientNet-Lite0, ImageNet backbone.
nice -n 19 python3 -m train fit --arch efflite0 --data "$W/t41,$W/t44" --list splits/train.txt \
    --lr 1e-3 --batch 16 --max-minutes "$MIN" --threads 1 --seed 41 --out "$W/eff" &
wait

for c in rt eff; do
    python3 -m train export --run "$W/$c" --out "$W/$c.onnx"
    python3 -m train export --run "$W/$c" --out "$W/$c-single.onnx" --tta none
    for s in w42 x43; do
        for m in "$c" "$c-single"; do
            python3 -m train eval --model "$W/$m.onnx" --data "$W/$s" --json "$W/$m.$s.json" | head -n 1
        done
    done
done
python3 -m train latency "$W/rt.onnx" "$W/eff.onnx" "$W/eff-single.onnx" --threads 2 --runs 100
echo "Choose on w42/x43 (see models/MODEL_CARD.md), copy the winner to models/keypoints-rt.onnx, then once:"
echo "  cargo run --release -- eval --detector onnx --model models/keypoints-rt.onnx --testset v2"
