#!/usr/bin/env bash
# The demo: builds whatever is missing (the patched Blender, with progress), creates the memo's
# brow-furrow scene, renders the Figure-1-style comparison POLY | LIMIT | POLY_TRANSLATION and saves
# the .blend; prints where both are. With a display and a terminal it also opens Blender on it.
#
#   scripts/demo.sh
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
out=${PTF_DEMO_DIR:-$repo/build/demo}
say() { printf '[demo] %s\n' "$*"; }

"$repo/scripts/install_deps.sh" --blender
say "building the patched Blender if needed (cold: about 17 min; afterwards seconds)"
"$repo/scripts/build_blender.sh"
blender=$repo/build/blender/bin/blender

say "building the brow-furrow scene and rendering the three frame types"
"$blender" -b --factory-startup --python-exit-code 1 --python "$repo/scripts/ptf_demo.py" -- --out "$out" \
  2>&1 | grep -E '^\[demo\]|[Ee]rror' | grep -v 'Color management' || true
[ -f "$out/brow_furrow_frame_types.png" ] && [ -f "$out/brow_furrow.blend" ] || {
  say "error: the demo did not produce its image and scene"; exit 1; }
say "image: $out/brow_furrow_frame_types.png"
say "scene: $out/brow_furrow.blend"
if [ -n "${DISPLAY:-}" ] && [ -t 0 ] && [ -z "${CI:-}" ]; then
  say "opening Blender on the scene"
  nohup "$blender" "$out/brow_furrow.blend" >/dev/null 2>&1 &
fi
