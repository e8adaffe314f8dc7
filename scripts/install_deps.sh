#!/usr/bin/env bash
# Installs every Debian package ptframes needs. Idempotent: packages already present are skipped,
# so a warm machine spends a second here.
#
#   scripts/install_deps.sh            core library, CLI, tests, benchmarks
#   scripts/install_deps.sh --blender  also what the patched Blender build and its tests need
#   ... --trixie-source                also Debian 13's source index (Blender 4.3.2's source)
set -euo pipefail

want_blender=0
want_trixie=0
for arg in "$@"; do
  case "$arg" in
    --blender) want_blender=1 ;;
    --trixie-source) want_trixie=1 ;;
    *) echo "install_deps.sh: unknown option '$arg'" >&2; exit 2 ;;
  esac
done

core_pkgs=(
  build-essential cmake ninja-build ccache pkg-config git
  libosd-dev libopenmesh-dev libembree-dev libtbb-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  clang llvm libclang-rt-dev
  clang-format clang-tidy flake8  # scripts/lint.sh
  python3 python3-numpy python3-openimageio  # the build's scripts and tests/scripts
)
# Lite Blender + OpenSubdiv + TBB + Python, GUI-capable (X11), and what its tests use.
blender_pkgs=(
  dpkg-dev
  python3-dev
  libpng-dev libjpeg-dev zlib1g-dev libzstd-dev libfreetype-dev libepoxy-dev
  libx11-dev libxi-dev libxxf86vm-dev libxfixes-dev libxrender-dev libxkbcommon-dev libxcursor-dev
  libxrandr-dev libxinerama-dev libgl-dev libegl-dev libgl1-mesa-dri libegl-mesa0
  libpugixml-dev libfftw3-dev libgmp-dev libboost-dev
  libopenimageio-dev
  lld  # links Blender 4.3.2 (scripts/build_blender.sh)
  xvfb xauth openimageio-tools python3-matplotlib
  slurm-wlm munge  # the farm test: scripts/slurm_local.sh runs its own daemons, not the services
)

pkgs=("${core_pkgs[@]}")
[ "$want_blender" = 1 ] && pkgs+=("${blender_pkgs[@]}")

missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

SUDO=""
[ "$(id -u)" = 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
if [ ${#missing[@]} -eq 0 ]; then
  echo "[deps] all ${#pkgs[@]} packages present"
else
  echo "[deps] installing ${#missing[@]} packages: ${missing[*]}"
  $SUDO apt-get update -q
  $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
  echo "[deps] done"
fi

# Source packages (the Blender build's and OpenSubdiv's regression shapes) come from deb-src lines
# of the machine's own Debian sources, added next to them when missing.
enable_deb_src() {
  if ! grep -rqs '^Types:.*deb-src' /etc/apt/sources.list.d/ && ! grep -qs '^deb-src' /etc/apt/sources.list; then
    echo "[deps] enabling deb-src from the machine's existing Debian sources"
    sed 's/^Types: deb$/Types: deb-src/' /etc/apt/sources.list.d/debian.sources \
      | $SUDO tee /etc/apt/sources.list.d/ptframes-deb-src.sources >/dev/null
    $SUDO apt-get update -q
  fi
}

enable_deb_src
# Blender 4.3.2 is Debian 13's: its source index is added next to the machine's own (the same
# archive, suite trixie, source only); nothing is installed from it.
if [ "$want_trixie" = 1 ] && [ ! -f /etc/apt/sources.list.d/ptframes-trixie-src.sources ]; then
  echo "[deps] adding Debian 13 (trixie) source index from the machine's own Debian archive"
  awk 'BEGIN { RS = ""; ORS = "\n\n" } /Suites: bookworm( |$)/ && /Types: deb/' \
      /etc/apt/sources.list.d/debian.sources \
    | sed -e 's/^Types: deb$/Types: deb-src/' -e 's/^Suites: .*/Suites: trixie/' \
    | $SUDO tee /etc/apt/sources.list.d/ptframes-trixie-src.sources >/dev/null
  $SUDO apt-get update -q
fi
# OpenSubdiv's regression shapes (regression/shapes/*.h of its Debian source package): the cages
# of the shape-suite test and the real-cage benchmarks. Kept in the cache, never in the clone.
cache=${PTF_CACHE:-$HOME/.cache/ptframes}
shapes=$cache/opensubdiv/shapes
if [ ! -f "$shapes/.ptf-extracted" ]; then
  echo "[deps] fetching OpenSubdiv's source package for its regression shapes"
  dl=$cache/opensubdiv/dl
  rm -rf "$dl" "$shapes" && mkdir -p "$dl" "$shapes"
  (cd "$dl" && apt-get source -q --download-only opensubdiv=3.5.0-2 >/dev/null 2>&1 \
     || apt-get source -q --download-only opensubdiv)
  tar -xJf "$dl"/opensubdiv_*.orig.tar.xz -C "$shapes" --strip-components=3 --wildcards '*/regression/shapes/*.h'
  rm -rf "$dl"
  touch "$shapes/.ptf-extracted"
  echo "[deps] $(ls "$shapes" | grep -c '^catmark_.*\.h$') catmark shapes in $shapes"
fi
