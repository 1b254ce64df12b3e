#!/usr/bin/env bash
# Every benchmark of docs/BENCHMARKS.md in one go, results as JSON and logs in OUT_DIR.
#   bash scripts/run_benchmarks.sh OUT_DIR [cuda|cpu]
# On the GPU: raw physics under the old and new settings and their one-change variants at 8192 worlds,
# env step vs raw physics at 1024-16384 worlds, training vs env-only at 4096 and 8192 under each CUDA
# graph mode and at 8192 under the old and the new physics, and the first-step (kernel compilation)
# time without any Warp kernel cache.
set -uo pipefail
out=${1:?usage: run_benchmarks.sh OUT_DIR [cuda|cpu]}
device=${2:-cuda}
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out"
export PYTHONUNBUFFERED=1
{ date -u +%FT%TZ; nvidia-smi --query-gpu=name,driver_version --format=csv,noheader 2>/dev/null || echo cpu; } > "$out/machine.txt"
if [ "$device" = cuda ]; then sizes="1024 4096 8192 16384"; train_sizes="4096 8192"; else sizes="8 64"; train_sizes="8"; fi
if [ "$device" = cuda ]; then physics=(--num-envs 8192); else physics=(--num-envs 16 --window-steps 8); fi
python "$here/bench_physics.py" --device "$device" "${physics[@]}" --settings old new new:cone=elliptic \
  new:iterations=5,ls_iterations=10 new:tolerance=1e-6 --out "$out/bench_physics.json" 2>&1 | grep --line-buffered -v '^Module ' | tee "$out/bench_physics.log"
python "$here/bench_env.py" --device "$device" --num-envs $sizes --out "$out/bench_env.json" 2>&1 | grep --line-buffered -v '^Module ' | tee "$out/bench_env.log"
if [ "$device" = cuda ]; then modes="warp warp_staged warp_staged_ex"; else modes="warp"; fi
python "$here/bench_train.py" --device "$device" --num-envs $train_sizes --graph-modes $modes --out "$out/bench_train.json" 2>&1 | grep --line-buffered -v '^Module ' | tee "$out/bench_train.log"
python "$here/bench_train.py" --device "$device" --num-envs ${train_sizes##* } --settings old new --rollouts host_loop \
  --out "$out/bench_train_settings.json" 2>&1 | grep --line-buffered -v '^Module ' | tee "$out/bench_train_settings.log"
if [ "$device" = cuda ]; then
  # First step with an empty kernel cache: every Warp kernel (MuJoCo Warp's and ours) compiles.
  WARP_CACHE_PATH=$(mktemp -d) python "$here/bench_env.py" --device cuda --num-envs 1024 --repeats 2 \
    --out "$out/bench_env_nocache.json" 2>&1 | grep --line-buffered -v '^Module ' | tail -4 | tee "$out/bench_env_nocache.log"
fi
# The G1 runner over DDS on loopback (CPU only, whatever the device): its real-time lateness and walks.
python "$here/bench_g1_runner.py" --policy "$here/../policies/quiet" --out "$out/g1_runner.json" --figure "$out/robot_walk.png" 2>&1 | tee "$out/g1_runner.log"
# The interactive viewer (C MuJoCo, on the CPU whatever the device): headless Chromium where installed.
browser=--browser; { [ -x /usr/bin/chromium ] && [ -x /usr/bin/chromedriver ]; } || browser=--no-browser
python "$here/bench_play.py" --compare "$here/../policies/baseline" $browser --out "$out/bench_play.json" 2>&1 \
  | grep --line-buffered -v '^Module ' | tee "$out/bench_play.log"
