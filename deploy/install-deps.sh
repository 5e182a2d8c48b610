#!/usr/bin/env bash
# Installs every Debian bookworm package isostream needs to build, test and run.
# Idempotent and non-interactive: packages already present are skipped by apt.
# Usage: deploy/install-deps.sh [--runtime | --image] [--bench]
#   (default)  build + test toolchain and libraries
#   --image    what building the programs needs, without test, lint and bench tools (Docker build stage)
#   --runtime  only the shared libraries the binaries link against (Docker runtime stage)
#   --bench    also VTK, the same-run baseline for bench/ (large; not needed for tests)
set -euo pipefail

mode=build
bench=0
for a in "$@"; do
  case "$a" in
    --runtime) mode=runtime ;;
    --image) mode=image ;;
    --bench) bench=1 ;;
    *) echo "install-deps.sh: unknown option $a" >&2; exit 2 ;;
  esac
done

runtime_pkgs=(libzmq5 libprotobuf32 libspdlog1.10 libfmt9 zlib1g libpng16-16 libtinygltf2d liblmdb0 libjs-three libnats3.4)
build_pkgs=(
  build-essential cmake ninja-build pkg-config git
  libzmq3-dev cppzmq-dev
  libprotobuf-dev protobuf-compiler
  libspdlog-dev libfmt-dev
  libcli11-dev libboost-dev liblmdb-dev libnats-dev
  zlib1g-dev libpng-dev
  libtinygltf-dev nlohmann-json3-dev libstb-dev
)
# chromium + node for the dashboard's browser test (playwright-core from npm
# drives Debian's chromium; nothing downloads a browser), prometheus for the
# monitoring test (promtool and a real scraper).
# clang-14 + its runtime (libFuzzer, sanitizers) for tests/fuzz/run.sh.
# pyzmq + python protobuf (Debian's /usr/bin/python3) for the independent CURVE client test;
# with numpy, venv and pip, the Python package's tests (pip install ./python into a venv), and
# matplotlib for its plotting example.
# nats-server for the cluster tests (each test starts its own on loopback ports).
test_pkgs=(libgtest-dev libgmock-dev libbenchmark-dev docker-compose shellcheck chromium prometheus clang-14 libclang-rt-14-dev python3-zmq python3-protobuf python3-numpy python3-venv python3-pip python3-matplotlib nats-server)
# Node.js: Debian's, unless one is already installed (a NodeSource nodejs
# bundles npm and conflicts with Debian's npm package).
command -v node >/dev/null || test_pkgs+=(nodejs)
command -v npm >/dev/null || test_pkgs+=(npm)
bench_pkgs=(libvtk9-dev python3-vtk9)

pkgs=()
case "$mode" in
  runtime) pkgs=("${runtime_pkgs[@]}") ;;
  image) pkgs=("${runtime_pkgs[@]}" "${build_pkgs[@]}") ;;
  *) pkgs=("${runtime_pkgs[@]}" "${build_pkgs[@]}" "${test_pkgs[@]}") ;;
esac
[ "$bench" = 1 ] && pkgs+=("${bench_pkgs[@]}")

missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
here=$(cd "$(dirname "$0")/.." && pwd)
# The browser test's npm packages, pinned by tests/browser/package-lock.json
# (npm's registry, at install time only; tests never download).
browser_packages() {
  [ "$mode" = build ] || return 0
  local want have
  want=$(sed -n 's/.*"playwright-core": "\(.*\)".*/\1/p' "$here/tests/browser/package.json")
  have=$(sed -n 's/^  "version": "\(.*\)",$/\1/p' "$here/tests/browser/node_modules/playwright-core/package.json" 2>/dev/null || true)
  if [ "$want" = "$have" ]; then
    echo "install-deps.sh: playwright-core $have present"
    return 0
  fi
  echo "install-deps.sh: npm ci in tests/browser (playwright-core $want)"
  (cd "$here/tests/browser" && npm ci --no-audit --no-fund --loglevel=error)
}

if [ "${#missing[@]}" -eq 0 ]; then
  echo "install-deps.sh: all ${#pkgs[@]} packages present"
  browser_packages
  exit 0
fi

SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO=sudo
export DEBIAN_FRONTEND=noninteractive
echo "install-deps.sh: installing ${missing[*]}"
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
browser_packages
