#!/usr/bin/env bash
# Train the paper's three policies (quiet, baseline, ablation) side by side on one GPU for a time budget,
# or resume them: a run folder that exists is continued.
#   bash scripts/train_variants.sh RUNS_DIR MINUTES [NUM_ENVS [train_warp.py flags for new runs...]]
# Each run is its own process writing RUNS_DIR/<run> and RUNS_DIR/<run>.log; JAX allocates GPU memory on
# demand so that the runs share the card. MINUTES is each run's --max-minutes of training iterations
# (compilation excluded); each run stops with a checkpoint and an exported policy.
# VARIANTS lists the runs (default: "quiet baseline ablation"). An entry is RUN[:CONFIG[:FLAGS]], CONFIG
# defaulting to RUN and FLAGS being extra train_warp.py flags for a new run, comma-separated, e.g.
#   VARIANTS="quiet quiet_ent:quiet:--ppo.entropy-coef=0.003 baseline"
set -uo pipefail
runs=${1:?usage: train_variants.sh RUNS_DIR MINUTES [NUM_ENVS [flags...]]}
minutes=${2:?usage: train_variants.sh RUNS_DIR MINUTES [NUM_ENVS [flags...]]}
envs=${3:-4096}
shift $(( $# < 3 ? $# : 3 ))
here=$(cd "$(dirname "$0")" && pwd)
export XLA_PYTHON_CLIENT_PREALLOCATE=false PYTHONUNBUFFERED=1
mkdir -p "$runs"
names=()
pids=()
for entry in ${VARIANTS:-quiet baseline ablation}; do
  IFS=: read -r name config extra <<< "$entry"
  config=${config:-$name}
  IFS=, read -r -a extra_flags <<< "${extra:-}"
  dir=$runs/$name
  if [ -d "$dir" ] && ! ls "$dir"/checkpoints/*/checksums.json > /dev/null 2>&1; then
    mv "$dir" "$dir.no-checkpoint-$(date +%s)"  # a start that failed before its first checkpoint
    echo "$name: moved aside a run folder without a checkpoint"
  fi
  if [ -f "$dir/config.json" ]; then
    args=(--resume --out "$dir" --max-minutes "$minutes" --iterations 1000000)
  else
    args=(--config "$config" --num-envs "$envs" --out "$dir" --max-minutes "$minutes" --iterations 1000000
      "$@" "${extra_flags[@]}")
  fi
  echo "$name: train_warp.py ${args[*]}"
  python "$here/train_warp.py" "${args[@]}" --no-progress >> "$runs/$name.log" 2>&1 &
  pids+=($!)
  names+=("$name")
  sleep 10  # stagger the model builds and compilations
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=1; done
for name in "${names[@]}"; do echo "== $name"; grep -v '^Module ' "$runs/$name.log" | tail -3; done
exit $status
