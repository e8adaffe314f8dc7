#!/usr/bin/env bash
# The whole test suite: installs what is missing, builds, runs every test under ctest.
#
#   scripts/test.sh
#
# Environment: PTF_BUILD_DIR (default build), PTF_JOBS (default: all cores).
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
build=${PTF_BUILD_DIR:-$repo/build}
jobs=${PTF_JOBS:-$(nproc)}
say() { printf '[test] %s\n' "$*"; }

"$repo/scripts/install_deps.sh"

say "configuring $build"
cmake -S "$repo" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_CXX_COMPILER_LAUNCHER=ccache >/dev/null
say "building core, CLI, tests and benchmarks"
cmake --build "$build" -j "$jobs"
say "running tests"
ctest --test-dir "$build" --output-on-failure -j "$jobs"
