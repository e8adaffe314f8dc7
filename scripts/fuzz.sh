#!/usr/bin/env bash
# Builds the libFuzzer targets (Clang, ASan + UBSan) and runs each for a bounded time on the
# committed seed corpus. Fails on any crash, leak, timeout or sanitizer report; a crashing input is
# saved under build/fuzz/artifacts/ (turn it into a regression test and a corpus seed).
#
#   scripts/fuzz.sh                           (CI: seed 1, a fixed number of inputs per target)
#   PTF_FUZZ_SEED=0 scripts/fuzz.sh 3600      (hunt: a random seed, an hour per target)
#
# CI explores the same inputs every run and fails only on what a developer reproduces with this
# script; new bugs are hunted with random seeds and longer runs.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
seconds=${1:-${PTF_FUZZ_SECONDS:-60}}
hunting=${1:-${PTF_FUZZ_SEED:-}}
build=${PTF_BUILD_DIR:-$repo/build}/fuzz
say() { printf '[fuzz] %s\n' "$*"; }

say "building the fuzz targets (clang++, ASan + UBSan + libFuzzer)"
cmake -S "$repo" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
  -DPTF_FUZZ=ON -DPTF_BUILD_TESTS=OFF -DPTF_BUILD_BENCHMARKS=OFF \
  -DCMAKE_CXX_COMPILER_LAUNCHER=ccache >/dev/null
cmake --build "$build"
mkdir -p "$build/artifacts"
# Inputs per target in a default run, each well inside the 3 x SECONDS cap (measured on 2 cores:
# bind data about 3,400 inputs/s, OBJ reader 320/s, affector 580/s, so about a minute each). With
# the fixed seed a run of this length repeats exactly what was verified clean (a run the cap cut
# short would not); a SECONDS argument or PTF_FUZZ_SEED switches to time-bounded hunting.
declare -A runs=([fuzz_bind_data]=200000 [fuzz_obj_reader]=20000 [fuzz_affector]=35000)
for target in fuzz_bind_data fuzz_obj_reader fuzz_affector; do
  work=$build/corpus/$target   # new inputs of this run; the committed seeds stay untouched
  rm -rf "$work" && mkdir -p "$work"  # every run starts from the committed seeds alone
  say "$target: ${hunting:+${seconds} s, random seed}${hunting:-${runs[$target]} inputs, seed 1}"
  status=0
  limit=(-max_total_time="$seconds")
  [ -n "$hunting" ] || limit=(-runs="${runs[$target]}" -max_total_time=$((3 * seconds)))
  "$build/bin/$target" -seed="${PTF_FUZZ_SEED:-1}" "${limit[@]}" -timeout=10 -rss_limit_mb=2048 \
    -print_final_stats=1 -artifact_prefix="$build/artifacts/$target-" \
    "$work" "$repo/tests/fuzz/corpus/$target" > "$build/$target.log" 2>&1 || status=$?
  grep -aE '^(#[0-9]+ *DONE|stat::number_of_executed_units|==[0-9]+==ERROR|SUMMARY)' "$build/$target.log" || true
  if [ "$status" -ne 0 ]; then
    tail -40 "$build/$target.log"
    say "$target FAILED (exit $status; input saved in $build/artifacts)"
    exit 1
  fi
done
say "all fuzz targets ran clean"
