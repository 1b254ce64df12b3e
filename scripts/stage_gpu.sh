#!/usr/bin/env bash
# Stage what the GPU machine lacks in TWO device calls instead of the three of
# ../shared/device/stage.sh: the same wheels (that script downloads them into its cache; run it once
# first), installed here into a Python 3.12 tree, without what a CUDA run never loads (Warp's CPU JIT
# warp-clang.so, 66 MB, and Warp's tests and examples), packed with xz (warp.so: 285 MB -> 81 MB).
# It adds the project's pure-Python dependencies that the GPU machine lacks (tyro, tensorboardX, tqdm
# and theirs). The result is .dev/x1 and .dev/x2 (ignored by git; .dev/1..3 of stage.sh stay as a
# fallback, without those):
#   run(command="bash .dev/x1/recv.sh", carry=[".dev/x1"])
#   run(command="bash .dev/x2/recv.sh && export PYTHONPATH=/tmp/site:$PWD MENAGERIE_ROOT=/tmp/menagerie && ...",
#       carry=[".dev/x2"])
# Without warp-clang.so Warp has no CPU device on the GPU machine; nothing there needs one. Run it with
# the project's virtualenv active (the extras take its versions).
set -euo pipefail
top=$(git rev-parse --show-toplevel)
cd "$top"
cache=${DEV_WHEEL_CACHE:-$HOME/.cache/qw-device-wheels}
shared=$top/../shared
# The project's pure-Python dependencies that the GPU machine lacks (it has jax, flax, optax, orbax,
# onnx, onnxruntime and matplotlib), at this environment's versions: without them train_warp.py stops
# at its first import there.
extras=()
for name in tyro docstring-parser typeguard tensorboardx tqdm; do
  version=$(python3 -c "import importlib.metadata as m, sys; print(m.version(sys.argv[1]))" "$name" 2>/dev/null) ||
    { echo "stage_gpu.sh: $name is not installed here; activate the project's virtualenv first" >&2; exit 1; }
  extras+=("$name==$version")
done
mkdir -p "$cache"
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 -d "$cache" "${extras[@]}"
# The newest wheel of each package in the cache, as stage.sh picks them (an older version left in the
# cache would otherwise be installed over it).
wheels=()
for f in $(ls -t "$cache"/*.whl 2>/dev/null); do
  name=$(basename "$f"); name=${name%%-*}
  [[ " ${wheels[*]##*/} " == *" $name-"* ]] || wheels+=("$f")
done
(( ${#wheels[@]} )) || { echo "stage_gpu.sh: no wheels in $cache; run ../shared/device/stage.sh first" >&2; exit 1; }
build=$(mktemp -d)
trap 'rm -rf "$build"' EXIT
python3 -m pip install -q --no-index --no-deps --no-compile --target "$build/site" --python-version 3.12 \
  --implementation cp --only-binary=:all: --platform manylinux_2_28_x86_64 "${wheels[@]}"
rm -rf "$build"/site/warp/bin/warp-clang.so "$build"/site/warp/tests "$build"/site/warp/examples
tar -cf - -C "$build/site" . | xz -9 -T0 > "$build/site.tar.xz"
sum=$(sha256sum "$build/site.tar.xz" | cut -d' ' -f1)
size=$(stat -c %s "$build/site.tar.xz")
rm -rf .dev/x1 .dev/x2 && mkdir -p .dev/x1 .dev/x2
head -c $(( size / 2 )) "$build/site.tar.xz" > .dev/x1/part
tail -c +$(( size / 2 + 1 )) "$build/site.tar.xz" > .dev/x2/part
cat > .dev/x1/recv.sh <<'EOS'
#!/usr/bin/env bash
set -e
mkdir -p /tmp/stage && cp "$(dirname "$0")/part" /tmp/stage/part.1 && ls /tmp/stage
EOS
cat > .dev/x2/recv.sh <<EOS
#!/usr/bin/env bash
set -e
here=\$(cd "\$(dirname "\$0")" && pwd)
cd /tmp/stage 2>/dev/null && [ -f part.1 ] || { echo "part 1 missing: the machine was not the same warm one; send .dev/x1 again" >&2; exit 1; }
cat part.1 "\$here/part" > site.tar.xz
echo "$sum  site.tar.xz" | sha256sum -c --quiet
rm -rf /tmp/site && python3 -c "import tarfile; tarfile.open('site.tar.xz', 'r:xz').extractall('/tmp/site', filter='data')"
EOS
cache_tgz=$(ls "$shared"/device/warpcache-warp*-sm90.tgz 2>/dev/null | head -n 1 || true)
if [[ -n $cache_tgz ]]; then
  cp "$cache_tgz" .dev/x2/warpcache.tgz
  echo 'mkdir -p ~/.cache && tar -xzf "$here/warpcache.tgz" -C ~/.cache' >> .dev/x2/recv.sh
fi
if [[ -f $shared/menagerie/unitree_g1/g1_mjlab.xml ]]; then
  mkdir -p .dev/x2/menagerie/unitree_g1
  cp "$shared"/menagerie/unitree_g1/*.xml .dev/x2/menagerie/unitree_g1/
  echo 'rm -rf /tmp/menagerie && cp -r "$here/menagerie" /tmp/menagerie' >> .dev/x2/recv.sh
fi
echo 'echo "installed into /tmp/site:"; ls /tmp/site | grep -v dist-info | tr "\n" " "; echo' >> .dev/x2/recv.sh
chmod +x .dev/x1/recv.sh .dev/x2/recv.sh
du -sh .dev/x1 .dev/x2
