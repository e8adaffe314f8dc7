#!/usr/bin/env bash
# The demo: builds what is missing, then deforms the memo's brow-furrow scene with each frame type
# through the `ptf` tool and prints where the results are.
#
#   scripts/demo.sh
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
build=${PTF_BUILD_DIR:-$repo/build}
out=$build/demo
say() { printf '[demo] %s\n' "$*"; }

"$repo/scripts/install_deps.sh"
say "building the core and the ptf tool"
cmake -S "$repo" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_CXX_COMPILER_LAUNCHER=ccache >/dev/null
cmake --build "$build" --target ptf

say "writing the brow-furrow scene to $out"
python3 "$repo/scripts/brow_furrow_scene.py" "$out"
for type in poly limit poly-translation; do
  "$build/bin/ptf" bind --affector "$out/cage_rest.obj" --mesh "$out/skin.obj" \
    --frame-type "$type" -o "$out/brow_$type.ptfb"
  "$build/bin/ptf" deform "$out/brow_$type.ptfb" --affector "$out/cage_posed.obj" \
    -o "$out/brow_$type.obj"
  say "$type: $out/brow_$type.obj"
done
say "posed cage: $out/cage_posed.obj (open the OBJs side by side: POLY crunches at the fold,"
say "LIMIT loses depth, POLY_TRANSLATION keeps both the depth and a smooth fold)"
