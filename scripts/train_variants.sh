#!/usr/bin/env bash
# Train the paper's three policies (quiet, baseline, ablation) side by side on one GPU for a time budget,
# or resume them: a run folder that exists is continued.
#   bash scripts/train_variants.sh RUNS_DIR MINUTES [NUM_ENVS [train_warp.py flags for new runs...]]
# Each variant is its own process writing RUNS_DIR/<variant> and RUNS_DIR/<variant>.log; JAX allocates
# GPU memory on demand so that the three share the card. MINUTES is each run's --max-minutes of training
# iterations (compilation excluded); each run stops with a checkpoint and an exported policy.
# VARIANTS="quiet" trains a subset (default: all three).
set -uo pipefail
runs=${1:?usage: train_variants.sh RUNS_DIR MINUTES [NUM_ENVS [flags...]]}
minutes=${2:?usage: train_variants.sh RUNS_DIR MINUTES [NUM_ENVS [flags...]]}
envs=${3:-4096}
shift $(( $# < 3 ? $# : 3 ))
here=$(cd "$(dirname "$0")" && pwd)
export XLA_PYTHON_CLIENT_PREALLOCATE=false PYTHONUNBUFFERED=1
mkdir -p "$runs"
variants=${VARIANTS:-quiet baseline ablation}
pids=()
for variant in $variants; do
  dir=$runs/$variant
  if [ -f "$dir/config.json" ]; then
    args=(--resume --out "$dir" --max-minutes "$minutes" --iterations 1000000)
  else
    args=(--config "$variant" --num-envs "$envs" --out "$dir" --max-minutes "$minutes" --iterations 1000000 "$@")
  fi
  echo "$variant: train_warp.py ${args[*]}"
  python "$here/train_warp.py" "${args[@]}" --no-progress >> "$runs/$variant.log" 2>&1 &
  pids+=($!)
  sleep 10  # stagger the model builds and compilations
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=1; done
for variant in $variants; do echo "== $variant"; grep -v '^Module ' "$runs/$variant.log" | tail -3; done
exit $status
