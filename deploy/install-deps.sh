#!/usr/bin/env bash
# Installs every Debian bookworm package isostream needs to build, test and run.
# Idempotent and non-interactive: packages already present are skipped by apt.
# Usage: deploy/install-deps.sh [--runtime] [--bench]
#   (default)  build + test toolchain and libraries
#   --runtime  only the shared libraries the binaries link against (Docker runtime stage)
#   --bench    also VTK, the same-run baseline for bench/ (large; not needed for tests)
set -euo pipefail

mode=build
bench=0
for a in "$@"; do
  case "$a" in
    --runtime) mode=runtime ;;
    --bench) bench=1 ;;
    *) echo "install-deps.sh: unknown option $a" >&2; exit 2 ;;
  esac
done

runtime_pkgs=(libzmq5 libprotobuf32 libspdlog1.10 libfmt9 zlib1g libpng16-16 libcpp-httplib0.11 libtinygltf2d)
build_pkgs=(
  build-essential cmake ninja-build pkg-config git
  libzmq3-dev cppzmq-dev
  libprotobuf-dev protobuf-compiler
  libspdlog-dev libfmt-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libcli11-dev libcpp-httplib-dev
  zlib1g-dev libpng-dev
  libtinygltf-dev nlohmann-json3-dev libstb-dev
  docker-compose shellcheck
)
bench_pkgs=(libvtk9-dev python3-vtk9)

pkgs=()
if [ "$mode" = runtime ]; then pkgs=("${runtime_pkgs[@]}"); else pkgs=("${runtime_pkgs[@]}" "${build_pkgs[@]}"); fi
[ "$bench" = 1 ] && pkgs+=("${bench_pkgs[@]}")

missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ "${#missing[@]}" -eq 0 ]; then
  echo "install-deps.sh: all ${#pkgs[@]} packages present"
  exit 0
fi

SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO=sudo
export DEBIAN_FRONTEND=noninteractive
echo "install-deps.sh: installing ${missing[*]}"
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
