#!/usr/bin/env bash
# Regenerate the Table II comparison: collect a task's demos, train AutoMA, ModAttn and
# Image-BC on the same data and step budget, evaluate each in robosuite, write table.md.
# Usage: experiments/table2/run.sh [TASK]
#   (env: DEMOS, STEPS, IMAGE_BC_STEPS, TRIALS, WORKERS, METHODS)
# Image-BC runs at about 1 step/s on 2 cores (ResNet-18 at half width, 128 px), so it gets
# its own step budget: IMAGE_BC_STEPS, by default about the wall time of STEPS for the others.
# Logs (not checkpoints or datasets) go to experiments/table2/logs/.
set -euo pipefail
cd "$(dirname "$0")/../.."
export MUJOCO_GL=egl
TASK="${1:-lift}"
DEMOS="${DEMOS:-100}"
STEPS="${STEPS:-2000}"
IMAGE_BC_STEPS="${IMAGE_BC_STEPS:-600}"
TRIALS="${TRIALS:-100}"
WORKERS="${WORKERS:-2}"
METHODS="${METHODS:-automa modattn image-bc}"
LOGS=experiments/table2/logs
AUTOMA=.venv/bin/automa
mkdir -p "$LOGS"

"$AUTOMA" collect "$TASK" --demos "$DEMOS" --out "data/$TASK.hdf5" --image 128 \
  --workers "$WORKERS" --no-progress --json > "$LOGS/collect_$TASK.json"
for method in $METHODS; do
  run="runs/$TASK-$method"
  flags=(--config experiments/table2/compiled.toml)
  [ "$method" != automa ] && flags+=(--baseline "$method")
  steps="$STEPS"
  if [ "$method" = image-bc ]; then
    flags=(--baseline image-bc --config experiments/table2/image_bc.toml)
    steps="$IMAGE_BC_STEPS"
  fi
  if [ ! -f "$run/run.json" ]; then
    resume=()
    [ -f "$run/latest.ckpt" ] && resume=(--resume)
    if [ "${#resume[@]}" -gt 0 ]; then
      "$AUTOMA" train "hierarchies/$TASK.hier" --data "data/$TASK.hdf5" --out "$run" \
        --resume --json > "$LOGS/train_${TASK}_$method.json" 2> "$LOGS/train_${TASK}_$method.err"
    else
      /usr/bin/time -v "$AUTOMA" train "hierarchies/$TASK.hier" --data "data/$TASK.hdf5" \
        --steps "$steps" "${flags[@]}" --out "$run" --json \
        > "$LOGS/train_${TASK}_$method.json" 2> "$LOGS/train_${TASK}_$method.err"
    fi
  fi
  cp "$run/log.jsonl" "$LOGS/log_${TASK}_$method.jsonl"
  cp "$run/config.json" "$LOGS/config_${TASK}_$method.json"
  # --resume: a killed script finishes its evaluation; eval itself writes eval_*.json.
  "$AUTOMA" eval "$run/latest.ckpt" --task "$TASK" --trials "$TRIALS" --workers "$WORKERS" \
    --video "$run/videos" --videos 3 --log "$LOGS/eval_${TASK}_$method.jsonl" --quiet --resume
  if [ "$method" != image-bc ]; then
    "$AUTOMA" inspect "$run/latest.ckpt" --data "data/$TASK.hdf5" --json \
      > "$LOGS/inspect_${TASK}_$method.json"
  fi
done
.venv/bin/python experiments/table2/table.py > experiments/table2/table.md
cat experiments/table2/table.md
