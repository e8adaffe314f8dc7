#!/usr/bin/env bash
# Installs every Debian package ptframes needs. Idempotent: packages already present are skipped,
# so a warm machine spends a second here.
#
#   scripts/install_deps.sh            core library, CLI, tests, benchmarks
#   scripts/install_deps.sh --blender  also what the patched Blender build and its tests need
set -euo pipefail

want_blender=0
for arg in "$@"; do
  case "$arg" in
    --blender) want_blender=1 ;;
    *) echo "install_deps.sh: unknown option '$arg'" >&2; exit 2 ;;
  esac
done

core_pkgs=(
  build-essential cmake ninja-build ccache pkg-config git
  libosd-dev libopenmesh-dev libembree-dev libtbb-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  clang llvm libclang-rt-dev
)
# Lite Blender + OpenSubdiv + TBB + Python, GUI-capable (X11), and what its tests use.
blender_pkgs=(
  dpkg-dev
  python3-dev python3-numpy
  libpng-dev libjpeg-dev zlib1g-dev libzstd-dev libfreetype-dev libepoxy-dev
  libx11-dev libxi-dev libxxf86vm-dev libxfixes-dev libxrender-dev libxkbcommon-dev libxcursor-dev
  libxrandr-dev libxinerama-dev libgl-dev libegl-dev libgl1-mesa-dri libegl-mesa0
  libpugixml-dev libfftw3-dev libgmp-dev libboost-dev
  xvfb xauth openimageio-tools python3-matplotlib
)

pkgs=("${core_pkgs[@]}")
[ "$want_blender" = 1 ] && pkgs+=("${blender_pkgs[@]}")

missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "[deps] all ${#pkgs[@]} packages present"
  exit 0
fi

SUDO=""
[ "$(id -u)" = 0 ] || SUDO="sudo"
echo "[deps] installing ${#missing[@]} packages: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
echo "[deps] done"
