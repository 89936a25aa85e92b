#!/usr/bin/env bash
# Reproduces models/keypoints-rt.onnx from nothing but this repository:
#   bash train/reproduce-rt.sh [WORKDIR]       (default /tmp/ibvsd-rt; ~4-5 h on 2 CPU cores)
# Needs the photo sources of stage 5: `pip install scikit-image` and
# `apt-get install plasma-workspace-wallpapers ukui-wallpapers lomiri-wallpapers`
# (or PHOTO_SOURCES="DIR1 DIR2", folders of any photographs).
# The shipped model was trained in five stages, each starting from the last
# (the first three on wall-clock budgets; here each runs the step count the
# shipped run reached, with the cosine schedule following steps, so the
# result is close to, not bit-identical with, the shipped file):
#   1. from scratch on g11, g12 (2 x 3500 seeded renders, default mix), lr 2e-3;
#   2. exported without the ensemble, fine-tuned from that ONNX (BatchNorms
#      folded and frozen from here on) on g11-g14, lr 5e-4;
#   3. on g11-g14, lr 4e-4;
#   4. on g11-g14 + h15 (3500 renders with --mix hard: distractors, low
#      light, shadows and steep views weighted up), lr 3e-4; best validation
#      checkpoint exported with the flip ensemble in the graph (--tta flip4);
#   5. on g11-g14 + h15 + p16 (3500, default mix) + p18 (3500, hard mix), the
#      p sets with real photographs on tables and distractors (`--photos`: a
#      bank of 3 crops per photo; the sources whose content hash starts 0-2, and
#      the motorcycle stereo pair, are held out into a second bank for the test set p17),
#      lr 3e-4; best validation checkpoint exported with the ensemble and, after
#      it, the line refinement and the order rule near ties (--refine lines, the
#      export default; nothing learned).
# Then evaluation on the held-out splits and on the frozen test set v1.
set -euo pipefail
cd "$(dirname "$0")/.."
W=${1:-/tmp/ibvsd-rt}
S1=${S1:-11000}
S2=${S2:-7090}
S3=${S3:-5800}
S4=${S4:-12404}
S5=${S5:-15968}
G="$W/g11,$W/g12,$W/g13,$W/g14"
mkdir -p "$W"
cargo build -q --release -p ibvs-sim --example train_dataset
GEN=./target/release/examples/train_dataset
for s in 11 12 13 14; do
    [ -f "$W/g$s/labels.csv" ] || $GEN --count 3500 --seed $s --out "$W/g$s"
done
[ -f "$W/h15/labels.csv" ] || $GEN --count 3500 --seed 15 --mix hard --out "$W/h15"
[ -f "$W/v1/labels.csv" ] || $GEN --testset sim/testsets/v1.json --out "$W/v1"
if [ ! -d "$W/photos" ]; then
    # shellcheck disable=SC2086
    python3 -m train photos --out "$W/photos" $(for d in ${PHOTO_SOURCES:-}; do echo --source "$d"; done) --crops 3 --seed 0
    mkdir -p "$W/photos_test"
    for f in "$W"/photos/*.png; do
        case "$(basename "$f")" in
            *-[012][0-9a-f][0-9a-f][0-9a-f][0-9a-f][0-9a-f]-[0-9].png | motorcycle_*) mv "$f" "$W/photos_test/" ;;
        esac
    done
fi
[ -f "$W/p16/labels.csv" ] || $GEN --count 3500 --seed 16 --photos "$W/photos" --out "$W/p16"
[ -f "$W/p17/labels.csv" ] || $GEN --count 420 --seed 17 --photos "$W/photos_test" --out "$W/p17"
[ -f "$W/p18/labels.csv" ] || $GEN --count 3500 --seed 18 --mix hard --photos "$W/photos" --out "$W/p18"
fit() { python3 -m train fit --arch rt --list splits/train.txt --batch 16 --lr-schedule cosine --threads 2 "$@"; }
fit --data "$W/g11,$W/g12" --steps "$S1" --lr 2e-3 --seed 1 --out "$W/s1"
python3 -m train export --run "$W/s1" --out "$W/s1.onnx" --tta none --refine none
fit --data "$G" --steps "$S2" --lr 5e-4 --seed 2 --init "$W/s1.onnx" --out "$W/s2"
fit --data "$G" --steps "$S3" --lr 4e-4 --seed 3 --init "$W/s2/best.pt" --out "$W/s3"
fit --data "$G,$W/h15" --steps "$S4" --lr 3e-4 --seed 4 --init "$W/s3/last.pt" --out "$W/s4"
fit --data "$G,$W/h15,$W/p16,$W/p18" --steps "$S5" --lr 3e-4 --seed 5 --init "$W/s4/best.pt" --out "$W/s5"
python3 -m train export --run "$W/s5" --out "$W/keypoints-rt.onnx" --tta flip4 \
    --reference "$W/keypoints-rt.reference" --reference-image "$W/v1/images/00000.png"
python3 -m train eval --model "$W/keypoints-rt.onnx" --data "$G" --list splits/test.txt
python3 -m train eval --model "$W/keypoints-rt.onnx" --data "$W/h15" --list splits/test.txt
python3 -m train eval --model "$W/keypoints-rt.onnx" --data "$W/p16,$W/p18" --list splits/test.txt
python3 -m train eval --model "$W/keypoints-rt.onnx" --data "$W/p17"
python3 -m train eval --model "$W/keypoints-rt.onnx" --data "$W/v1"
