#!/usr/bin/env bash
# The main job on a built-in default: installs dependencies, builds, and runs
# isostreamd + a simulated gateway (six-peaks field, drifting, with sensor
# dropouts) + a file watcher + the browser dashboard (its URL is printed:
# http://127.0.0.1:8080/) for about 30 s (deploy/run-local.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
deploy/install-deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build build --parallel "$(nproc)" --target isostreamd isostream
deploy/run-local.sh --duration "${ISOSTREAM_DEMO_SECONDS:-30}"
