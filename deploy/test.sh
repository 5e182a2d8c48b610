#!/usr/bin/env bash
# Installs dependencies, builds, and runs the whole test suite with ctest.
#   ISOSTREAM_BUILD_DIR   build folder (default: build)
#   ISOSTREAM_BUILD_TYPE  Release (default) or asan
set -euo pipefail
cd "$(dirname "$0")/.."
build=${ISOSTREAM_BUILD_DIR:-build}
type=${ISOSTREAM_BUILD_TYPE:-Release}
deploy/install-deps.sh
cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE="$type" -DISOSTREAM_BUILD_BENCH="${ISOSTREAM_BUILD_BENCH:-OFF}"
cmake --build "$build" --parallel "$(nproc)"
ctest --test-dir "$build" --output-on-failure --parallel "$(nproc)" --timeout 600
