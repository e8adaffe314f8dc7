#!/usr/bin/env bash
# The whole test suite: installs what is missing, builds the core and the patched Blender, checks
# style and static analysis (scripts/lint.sh), runs the core tests under ASan + UBSan, the fuzz
# targets for a bounded time, and every test (core suite, scripts, the tests inside Blender) under
# ctest.
#
#   scripts/test.sh
#
# Environment: PTF_BLENDER_VERSION (4.3.2, or 3.4.1), PTF_BUILD_DIR (default build), PTF_JOBS
# (default: all cores).
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
build=${PTF_BUILD_DIR:-$repo/build}
jobs=${PTF_JOBS:-$(nproc)}
say() { printf '[test] %s\n' "$*"; }

"$repo/scripts/install_deps.sh" --blender

version=${PTF_BLENDER_VERSION:-4.3.2}
say "building the patched Blender $version (cold: about 17 min; afterwards seconds)"
PTF_BLENDER_VERSION=$version "$repo/scripts/build_blender.sh"
# A scene saved bound by Blender 3.4.1 must open in 4.3.2 bound (tests/blender/cross_version.py):
# run when this clone has built both (PTF_BLENDER_VERSION=3.4.1 scripts/build_blender.sh once).
writer=
if [ "$version" = 4.3.2 ] && [ -x "$repo/build/blender-3.4.1/bin/blender" ]; then
  writer=$repo/build/blender-3.4.1/bin/blender
  say "also testing files saved by $writer"
fi

say "configuring $build"
cmake -S "$repo" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DPTF_BLENDER="$repo/build/blender-$version/bin/blender" \
  -DPTF_BLENDER_WRITER="$writer" -DPTF_WERROR=ON \
  -DPython3_EXECUTABLE=/usr/bin/python3 >/dev/null  # Debian's Python: it has python3-numpy
say "building core, CLI, tests and benchmarks (warnings are errors)"
cmake --build "$build" -j "$jobs"
say "style and static checks (scripts/lint.sh)"
"$repo/scripts/lint.sh" "$build"
say "core tests again under AddressSanitizer + UndefinedBehaviorSanitizer ($build/asan)"
cmake -S "$repo" -B "$build/asan" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DPTF_SANITIZE=ON \
  -DPTF_BUILD_BENCHMARKS=OFF -DCMAKE_CXX_COMPILER_LAUNCHER=ccache \
  -DPython3_EXECUTABLE=/usr/bin/python3 >/dev/null
cmake --build "$build/asan" -j "$jobs"
# Any report fails the test (-fno-sanitize-recover); out-of-memory returns null (std::bad_alloc) so
# the resource-limit test sees the core's error instead of ASan's abort.
ASAN_OPTIONS=allocator_may_return_null=1:detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1 \
  ctest --test-dir "$build/asan" --output-on-failure -j "$jobs" -E '^scripts\.'

say "fuzzing (fixed seed and input counts, about a minute per target)"
"$repo/scripts/fuzz.sh"

say "running tests"
ctest --test-dir "$build" --output-on-failure -j "$jobs"
