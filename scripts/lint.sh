#!/usr/bin/env bash
# Style and static checks; fails on the first finding. Run by scripts/test.sh before the tests.
#
#   scripts/lint.sh [BUILD_DIR]     BUILD_DIR: a configured build (compile_commands.json) for
#                                   clang-tidy; default build
#
# - clang-format (.clang-format) over core/, tests/ and benchmarks/;
# - Blender's own .clang-format over blender_modifier/: each Blender's layer with the style of that
#   Blender's source tree, the shared code with the default Blender's (trees that are not built
#   here are skipped: their source is what defines the style);
# - clang-tidy (.clang-tidy, every warning an error) over the core and the CLI;
# - flake8 (.flake8) over scripts/ and tests/.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
build=${1:-$repo/build}
cache=${PTF_CACHE:-$HOME/.cache/ptframes}
cd "$repo"
say() { printf '[lint] %s\n' "$*"; }

say "clang-format: core/ tests/ benchmarks/"
find core tests benchmarks \( -name '*.cpp' -o -name '*.h' -o -name '*.inc' \) -not -path '*/corpus/*' -print0 \
  | xargs -0 clang-format --dry-run -Werror

# A Blender's .clang-format as this clang-format reads it: keys it does not know (4.3 uses two of
# clang-format 16, InsertNewlineAtEOF and KeepEmptyLinesAtEOF) are dropped, one by one.
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
usable_style() {  # SRC_STYLE OUT
  cp "$1" "$2"
  local key
  for _ in 1 2 3 4 5 6 7 8; do
    key=$({ clang-format --style="file:$2" --dump-config 2>&1 >/dev/null || true; } \
      | sed -n "s/.*unknown key '\(.*\)'.*/\1/p" | head -1)
    [ -n "$key" ] || return 0
    sed -i "/^$key:/d" "$2"
  done
  return 1
}
declare -A blender_style=()
for series in 4.3 3.4; do
  src_style=$cache/$([ "$series" = 3.4 ] && echo blender || echo blender-4.3)/src/.clang-format
  [ -f "$src_style" ] || { say "Blender $series source not here: its layer's style is not checked"; continue; }
  usable_style "$src_style" "$tmp/blender-$series.clang-format"
  blender_style[$series]=$tmp/blender-$series.clang-format
done
for series in 4.3 3.4; do
  style=${blender_style[$series]:-}
  [ -n "$style" ] || continue
  say "clang-format (Blender $series's style): blender_modifier/$series/"
  clang-format --style="file:$style" --dry-run -Werror blender_modifier/"$series"/*.cc
done
for series in 4.3 3.4; do
  style=${blender_style[$series]:-}
  if [ -n "$style" ]; then
    say "clang-format (Blender $series's style): blender_modifier/common/"
    clang-format --style="file:$style" --dry-run -Werror blender_modifier/common/*.inc
    break
  fi
done

say "clang-tidy: core/ (compile commands of $build)"
[ -f "$build/compile_commands.json" ] || { echo "[lint] $build is not configured" >&2; exit 1; }
printf '%s\0' core/src/*.cpp core/cli/*.cpp \
  | xargs -0 -P "${PTF_JOBS:-$(nproc)}" -n 1 clang-tidy -p "$build" --quiet --warnings-as-errors='*' 2>/dev/null

say "flake8: scripts/ tests/"
flake8 scripts tests
say "clean"
