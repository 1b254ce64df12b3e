#!/usr/bin/env bash
# One call of the shared GPU machine (see docs/BENCHMARKS.md), which keeps nothing between calls:
# unpack the runs carried in .dev/runs, optionally measure the env at 1024-16384 worlds (bench_env) and
# also training against env-only at 4096 and 8192 (bench), train the variants side by side for what is left of
# CALL_SECONDS, then pack every run's newest checkpoint, logs and policy into OUT_DIR as runs.tgz.NN
# parts of at most 15 MiB (the device returns at most 8 files; carry the parts back in .dev/runs,
# they are unpacked first).
#   bash scripts/gpu_lease.sh OUT_DIR [CALL_SECONDS [bench|bench_env]]
# DEVICE=cpu NUM_ENVS=8 runs the same steps on the CPU (a dry run of the packing and resuming);
# VARIANTS="quiet" trains a subset of the three, or named recipes (see train_variants.sh); MARGIN_S
# (default 150) is the time kept for start-up, compilation, the staggered starts, export and packing;
# BENCH_ENVS (default "8192 1024 4096 16384") are bench_env's world counts.
# With MARGIN_S under about 90 s the call's timeout can stop train_warp.py after its last checkpoint
# but before its export (it happened on 2026-12-16); the archive then lacks policy.onnx, and
# scripts/export_onnx.py RUN_DIR exports it from the checkpoint on any machine.
set -uo pipefail
device=${DEVICE:-cuda}
envs=${NUM_ENVS:-4096}
out=${1:?usage: gpu_lease.sh OUT_DIR [CALL_SECONDS [bench|bench_env]]}
budget=${2:-570}
bench=${3:-}
case $bench in
  "" | bench | bench_env) ;;
  *) echo "gpu_lease.sh: the third argument is bench or bench_env, not '$bench'" >&2; exit 2 ;;
esac
start=$(date +%s)
root=$(cd "$(dirname "$0")/.." && pwd)
runs=$root/runs
mkdir -p "$out" "$runs" "$out/logs"
cd "$root"
for first in .dev/runs/*.tgz.00; do
  [ -e "$first" ] && cat "${first%.00}".?? | tar -xzf - -C "$runs" && echo "unpacked ${first%.tgz.00}"
done
flags=(--device "$device" --checkpoint-every 25)
if [ "$bench" = bench ] || [ "$bench" = bench_env ]; then
  # shellcheck disable=SC2086  # BENCH_ENVS is a list of world counts
  timeout 200 python scripts/bench_env.py --device "$device" --num-envs ${BENCH_ENVS:-8192 1024 4096 16384} \
    --repeats 3 --out "$out/logs/bench_env.json" 2>&1 | grep --line-buffered -v '^Module ' | tee "$out/logs/bench_env.log"
fi
if [ "$bench" = bench ]; then
  timeout 150 python scripts/bench_train.py --device "$device" --num-envs 8192 4096 --iterations 4 \
    --out "$out/logs/bench_train.json" 2>&1 | grep --line-buffered -v '^Module ' | tee "$out/logs/bench_train.log"
fi
left=$(( budget - ($(date +%s) - start) ))
minutes=$(python -c "print(round(max(0.5, ($left - ${MARGIN_S:-150}) / 60), 2))")
echo "training for $minutes min per run ($left s left in this call)"
timeout $(( left - 20 )) bash scripts/train_variants.sh "$runs" "$minutes" "$envs" "${flags[@]}"
files=()
for entry in ${VARIANTS:-quiet baseline ablation}; do
  variant=${entry%%:*}
  dir=$runs/$variant
  cp "$runs/$variant.log" "$out/logs/" 2>/dev/null
  [ -d "$dir/checkpoints" ] || continue
  latest=$(for c in "$dir"/checkpoints/*/checksums.json; do basename "$(dirname "$c")"; done | sort -n | tail -1)
  for f in config.json metrics.jsonl sessions.jsonl tb policy.onnx policy.json "checkpoints/$latest"; do
    [ -e "$dir/$f" ] && files+=("$variant/$f")
  done
done
# One archive for every run, in 15 MiB parts: the device returns at most 8 files of 16 MiB.
[ ${#files[@]} -gt 0 ] && tar -czf - -C "$runs" "${files[@]}" | split -b 15m -d - "$out/runs.tgz."
(nvidia-smi --query-gpu=name --format=csv,noheader || echo cpu; date -u +%FT%TZ) > "$out/logs/machine.txt" 2>&1
tar -czf "$out/logs.tgz" -C "$out" logs && rm -rf "$out/logs"
ls -la "$out"
