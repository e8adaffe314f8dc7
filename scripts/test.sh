#!/usr/bin/env bash
# The whole test suite: installs what is missing, builds the core and the patched Blender, runs
# every test (core GoogleTest suite and the tests inside Blender) under ctest.
#
#   scripts/test.sh
#
# Environment: PTF_BUILD_DIR (default build), PTF_JOBS (default: all cores).
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
build=${PTF_BUILD_DIR:-$repo/build}
jobs=${PTF_JOBS:-$(nproc)}
say() { printf '[test] %s\n' "$*"; }

"$repo/scripts/install_deps.sh" --blender

say "building the patched Blender (cold: about 30 min; afterwards seconds)"
"$repo/scripts/build_blender.sh"

say "configuring $build"
cmake -S "$repo" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DPTF_BLENDER="$repo/build/blender/bin/blender" \
  -DPython3_EXECUTABLE=/usr/bin/python3 >/dev/null  # Debian's Python: it has python3-numpy
say "building core, CLI, tests and benchmarks"
cmake --build "$build" -j "$jobs"
say "running tests"
ctest --test-dir "$build" --output-on-failure -j "$jobs"
