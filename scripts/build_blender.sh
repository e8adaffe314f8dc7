#!/usr/bin/env bash
# Builds Blender from Debian's source package with the SubD Affector modifier patched in.
#
#   scripts/build_blender.sh                              Blender 4.3.2 (Debian 13's source)
#   PTF_BLENDER_VERSION=3.4.1 scripts/build_blender.sh    Blender 3.4.1 (Debian 12's), kept for
#                                                         files and studios still on 3.x
#
# Configures the first time and builds incrementally after. Heavy state lives outside the clone, in
# $PTF_CACHE (default ~/.cache/ptframes): the pristine source, the patched source and the build
# tree of each version, so a fresh clone (CI) rebuilds only what changed. ccache is used with
# CCACHE_BASEDIR set above the trees. The runnable result is installed to build/blender-<version>/
# of this clone, and build/blender points at the last one built: build/blender/bin/blender runs
# from there with no environment variables.
set -euo pipefail

repo=$(cd "$(dirname "$0")/.." && pwd)
cache=${PTF_CACHE:-$HOME/.cache/ptframes}
version=${PTF_BLENDER_VERSION:-4.3.2}
case "$version" in
  3.4.1) series=3.4 work=$cache/blender debian=3.4.1+dfsg-2 deps=(--blender) ;;
  4.3.2) series=4.3 work=$cache/blender-4.3 debian=4.3.2+dfsg-2 deps=(--blender --trixie-source) ;;
  *) echo "build_blender.sh: PTF_BLENDER_VERSION must be 3.4.1 or 4.3.2, not '$version'" >&2; exit 2 ;;
esac
layer=$repo/blender_modifier/$series  # this Blender's layer; blender_modifier/common is shared
pristine=$work/pristine     # Debian's source, upstream layout (Debian's own install patches not applied)
src=$work/src               # pristine + our patches + the modifier and core sources
bld=$work/build
out=$repo/build/blender-$version
jobs=${PTF_JOBS:-$(nproc)}

say() { printf '[blender] %s\n' "$*"; }

"$repo/scripts/install_deps.sh" "${deps[@]}"

# 1. Source: Debian's package, extracted without Debian's patches (they move the install layout).
if [ ! -f "$pristine/.ptf-extracted" ]; then
  say "fetching Debian's blender $debian source package (deb-src: scripts/install_deps.sh)"
  rm -rf "$pristine" "$pristine.dl" && mkdir -p "$pristine.dl"
  if [ "$version" = 3.4.1 ]; then
    (cd "$pristine.dl" && apt-get source -q --download-only "blender=$debian")
    (cd "$pristine.dl" && dpkg-source --skip-patches -x "blender_$debian.dsc" tree >/dev/null)
    mv "$pristine.dl/tree" "$pristine"
  else
    # Debian 13's archive serves the tarballs but not the .dsc: apt-get fetches what it can, the
    # tarballs are checked against the SHA-256 sums of the Sources index, and the upstream one is
    # unpacked (the Debian one only holds packaging).
    (cd "$pristine.dl" && apt-get source -q --download-only "blender=$debian") || true
    sums=$(apt-cache showsrc blender | awk -v v="$debian" '
      /^Package:/ { in_v = 0 } $1 == "Version:" { in_v = ($2 == v) }
      in_v && /^Checksums-Sha256:/ { grab = 1; next } grab && /^ / { print $1 "  " $3; next } { grab = 0 }')
    orig=blender_${debian%-*}.orig.tar.xz
    (cd "$pristine.dl" && grep -F -e "$orig" -e "blender_$debian.debian.tar.xz" <<<"$sums" | sha256sum -c --quiet) \
      || { echo "[blender] $orig missing or not matching Debian's SHA-256" >&2; exit 1; }
    tar -xJf "$pristine.dl/$orig" -C "$pristine.dl"
    mv "$pristine.dl/blender-$version" "$pristine"
  fi
  rm -rf "$pristine.dl"
  touch "$pristine/.ptf-extracted"
fi

# 2. Patched source: a git checkout of the pristine tree, so re-patching rewrites only touched files
#    (unchanged files keep their mtimes and are not recompiled).
if [ ! -d "$src/.git" ]; then
  say "preparing patched source tree"
  rm -rf "$src" && cp -a "$pristine" "$src"
  git -C "$src" init -q && git -C "$src" add -A >/dev/null
  git -C "$src" -c user.name=ptf -c user.email=ptf@localhost commit -qm pristine
fi
# This Blender's patches, in order: the modifier's registration (subd_affector.patch) and what
# Debian 12's libraries need (4.3: openimageio_2.4.patch).
patches=("$layer"/*.patch)
want=$(cat "${patches[@]}" | sha1sum | cut -d' ' -f1)
have=$(cat "$src/.ptf-patch" 2>/dev/null || true)
if [ "$want" != "$have" ]; then
  say "applying ${patches[*]#"$repo/"}"
  # Files the old patch touched are reset and patched again; those that come out with the same
  # content get their old mtime back, so a patch edit recompiles only what it really changed (a
  # touched DNA header would otherwise rebuild most of Blender).
  keep=$(mktemp -d)
  git -C "$src" diff --name-only | while read -r f; do
    mkdir -p "$keep/$(dirname "$f")" && cp -p "$src/$f" "$keep/$f"
  done
  git -C "$src" checkout -q -- .
  for p in "${patches[@]}"; do git -C "$src" apply --whitespace=nowarn "$p"; done
  (cd "$keep" && find . -type f) | while read -r f; do
    if cmp -s "$keep/$f" "$src/$f"; then touch -r "$keep/$f" "$src/$f"; fi
  done
  rm -rf "$keep"
  echo "$want" > "$src/.ptf-patch"
fi
# The modifier, the core and the core's CMake file for Blender's build are copied in by content: a
# file is rewritten only when it differs, so unchanged sources are not recompiled.
copy_if_changed() {  # copy_if_changed FROM TO
  if ! cmp -s "$1" "$2"; then mkdir -p "$(dirname "$2")"; cp "$1" "$2"; fi
}
copy_if_changed "$layer/MOD_subdaffector.cc" \
  "$src/source/blender/modifiers/intern/MOD_subdaffector.cc"
copy_if_changed "$repo/blender_modifier/common/subd_affector_common.inc" \
  "$src/source/blender/modifiers/intern/subd_affector_common.inc"
copy_if_changed "$repo/blender_modifier/extern_ptframes.cmake" "$src/extern/ptframes/CMakeLists.txt"
copy_if_changed "$repo/core/sources.cmake" "$src/extern/ptframes/core/sources.cmake"
[ -f "$layer/unity_build.cmake" ] && copy_if_changed "$layer/unity_build.cmake" "$src/build_files/cmake/ptf_unity_build.cmake"
(cd "$repo/core" && find include src -type f) | while read -r f; do
  copy_if_changed "$repo/core/$f" "$src/extern/ptframes/core/$f"
done
(cd "$src/extern/ptframes/core" && find include src -type f) | while read -r f; do
  [ -e "$repo/core/$f" ] || rm -f "$src/extern/ptframes/core/$f"
done

# 3. Configure: lite + OpenSubdiv + TBB + Python + the OBJ importer (cages from other tools, the
#    tests' OpenSubdiv shapes), GUI-capable (X11), portable layout, Release. Reconfigured (an
#    incremental cmake run) only when these options change.
export CCACHE_BASEDIR=$cache CCACHE_NOHASHDIR=1 CCACHE_MAXSIZE=${CCACHE_MAXSIZE:-8G}
extra=()
if [ "$version" = 4.3.2 ]; then
  # A cold build's time goes to the C++ front end, so two levers on it: clang, whose front end is
  # about 18 % faster than GCC's on Blender's C++ (four heavy editors and sculpt files: 14.6 s
  # against 17.8 s), and unity builds of the heaviest libraries (blender_modifier/4.3/
  # unity_build.cmake). lld links the binary in seconds. Debian 12 has no shaderc for Vulkan.
  extra=(-DCMAKE_C_COMPILER=clang-14 -DCMAKE_CXX_COMPILER=clang++-14 -DWITH_LINKER_LLD=ON
         -DCMAKE_PROJECT_Blender_INCLUDE="$src/build_files/cmake/ptf_unity_build.cmake"
         -DWITH_VULKAN_BACKEND=OFF)
fi
config=(
  -C "$src/build_files/cmake/config/blender_lite.cmake"
  -DCMAKE_BUILD_TYPE=Release
  -DCMAKE_C_COMPILER_LAUNCHER=ccache -DCMAKE_CXX_COMPILER_LAUNCHER=ccache
  -DWITH_OPENSUBDIV=ON -DWITH_TBB=ON -DWITH_PYTHON=ON -DWITH_PYTHON_INSTALL=OFF
  -DWITH_PYTHON_NUMPY=OFF -DPYTHON_VERSION=3.11
  -DPYTHON_EXECUTABLE=/usr/bin/python3.11
  -DWITH_IO_WAVEFRONT_OBJ=ON
  -DWITH_HEADLESS=OFF -DWITH_GHOST_X11=ON -DWITH_GHOST_WAYLAND=OFF -DWITH_X11_XINPUT=ON
  -DWITH_INSTALL_PORTABLE=ON -DCMAKE_INSTALL_PREFIX="$bld/install"
  -DWITH_BUILDINFO=OFF
  ${extra[@]+"${extra[@]}"}
)
if [ ! -f "$bld/CMakeCache.txt" ] || [ "$(cat "$bld/.ptf-configure" 2>/dev/null)" != "${config[*]}" ]; then
  say "configuring"
  mkdir -p "$bld"
  # A different compiler cannot be switched in place: CMake's cache of the old one goes first
  # (ccache keeps the objects of either).
  compiler=$(printf '%s\n' "${config[@]}" | sed -n 's/^-DCMAKE_CXX_COMPILER=//p')
  if [ -f "$bld/CMakeCache.txt" ] && ! grep -qx "CMAKE_CXX_COMPILER:[A-Z]*=.*${compiler:-/usr/bin/c++}" "$bld/CMakeCache.txt"; then
    rm -rf "$bld/CMakeCache.txt" "$bld/CMakeFiles"
  fi
  cmake -S "$src" -B "$bld" -G Ninja "${config[@]}" > "$bld/configure.log" 2>&1 \
    || { tail -40 "$bld/configure.log"; exit 1; }
  echo "${config[*]}" > "$bld/.ptf-configure"
fi

# 4. Build (Ninja prints [done/total] progress) and install into the clone.
say "building with $jobs jobs (cold on 2 cores: about 30 min for 3.4.1, 17 for 4.3.2; incremental: seconds)"
cmake --build "$bld" -j "$jobs" 2>&1 | grep -E '^\[[0-9]+/[0-9]+\]|error|FAILED' \
  | awk '{ if ($0 ~ /^\[/) { n++; if (n % 100 == 0) print; } else print; fflush() }' || true
cmake --build "$bld" -j "$jobs"   # reports failure with the full error if the filtered run failed
cmake --install "$bld" >/dev/null
# --remove-destination: a Blender that is running from build/blender keeps its files.
mkdir -p "$out/bin"
cp -a --remove-destination "$bld/install/." "$out/bin/"
# The frame-type painting add-on, enabled at every start by a startup module.
scripts_dir=$out/bin/$series/scripts
# Linked, not copied (relative, inside this clone): the Blender of a clone always runs that clone's
# tools, and scripts that import ptframes_tools get the same modules as the enabled add-on.
# Blender 4.2+ searches its own scripts folder for add-ons only in addons_core/ (addons/ is for
# the user's and extra script folders), 3.x in addons/.
addons_dir=$scripts_dir/addons
[ -d "$scripts_dir/addons_core" ] && addons_dir=$scripts_dir/addons_core
rm -rf "$addons_dir/ptframes_tools" "$scripts_dir/startup/ptframes_startup.py"
ln -s "$(realpath --relative-to="$addons_dir" "$repo/scripts/ptframes_tools")" \
  "$addons_dir/ptframes_tools"
ln -s "$(realpath --relative-to="$scripts_dir/startup" "$repo/scripts/ptframes_startup.py")" \
  "$scripts_dir/startup/ptframes_startup.py"
# build/blender: the Blender built last (tests and tools find it there). A real directory there
# is an older layout of this script's own output.
if [ -d "$repo/build/blender" ] && [ ! -L "$repo/build/blender" ]; then rm -rf "$repo/build/blender"; fi
ln -sfn "blender-$version" "$repo/build/blender"
say "ready: $out/bin/blender, linked as build/blender (with the ptframes add-on)"
