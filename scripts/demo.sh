#!/usr/bin/env bash
# make demo: a small but real end-to-end job on the embedded simulator, a few minutes on 2 CPU cores.
#   collect labelled frames -> verify -> fine-tune a tiny CLIP -> train CNN+SYNC a few episodes -> evaluate the
#   checkpoint and the expert on fixed validation episodes -> compare -> Table III of the runs' emissions.
# Everything lands in runs/demo-<time>/ (one run directory per step).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin}
export OMP_NUM_THREADS=1 HF_HUB_OFFLINE=1
RUNS=runs/demo-$(date +%Y%m%d-%H%M%S)
common=(--runs-dir "$RUNS" --measure-secs 5)
step() { printf '\n\033[1m== %s\033[0m\n' "$*"; }

step "1/7 collect: 4 positions x 12 turns in 3 training rooms"
"$BIN/colman" collect --scenes FloorPlan201,FloorPlan202,FloorPlan203 --positions-per-scene 4 --name collect \
  "${common[@]}"

step "2/7 verify the dataset"
"$BIN/colman" collect --verify "$RUNS/collect/dataset"

step "3/7 fine-tune a tiny CLIP (configs/clip-tiny.json, random init) for 2 epochs"
"$BIN/colman" finetune-clip --data "$RUNS/collect/dataset" --model configs/clip-tiny.json --epochs 2 \
  --batch-size 16 --name finetune "${common[@]}"

step "4/7 train CNN+SYNC with A3C + DAgger for 6 episodes on 2 workers"
"$BIN/colman" train --encoder cnn --head sync --scene-type dynamic --scenes FloorPlan201,FloorPlan202 \
  --episodes 6 --workers 2 --val-every 0 --checkpoint-every 3 --name train "${common[@]}"

step "5/7 evaluate the checkpoint on 2 fixed validation episodes"
"$BIN/colman" eval --checkpoint "$RUNS/train/checkpoints/last.pt" --split val --scenes FloorPlan221 --episodes 2 \
  --name eval-trained "${common[@]}"

step "6/7 evaluate the shortest-path expert on the same episodes"
"$BIN/colman" eval --agent expert --split val --scenes FloorPlan221 --episodes 2 --name eval-expert "${common[@]}"
"$BIN/colman" eval --compare eval-trained eval-expert --runs-dir "$RUNS"

step "7/7 emissions of every step (Table III)"
"$BIN/colman" emissions report "$RUNS" --plot "$RUNS/emissions.png"

printf '\nDemo finished: %s\n' "$RUNS"
