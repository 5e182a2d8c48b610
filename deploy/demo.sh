#!/usr/bin/env bash
# The main job on a built-in default: installs dependencies, builds, and
# extracts a Marschner-Lobb isosurface with spline normals from a sparse grid.
set -euo pipefail
cd "$(dirname "$0")/.."
deploy/install-deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build build --parallel "$(nproc)" --target isostream
mkdir -p out
build/client/isostream extract --field marschner-lobb --n 128 --iso 0 --sparse --dropout 0.0 -o out/marschner-lobb.ply
echo "mesh: $(pwd)/out/marschner-lobb.ply"
