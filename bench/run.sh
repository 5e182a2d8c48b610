#!/usr/bin/env bash
# Every figure of docs/PERFORMANCE.md: isostream-bench at 1 and 2 threads
# (separate processes: VTK's TBB thread count is fixed per process) and the
# 512^3 memory measurement, and whether the machine's two vCPUs were
# independent while it ran (isostream-machine-phases). Installs VTK (the
# same-run baseline) first.
#   bench/run.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-bench-out}
mkdir -p "$out"
deploy/install-deps.sh --bench
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DISOSTREAM_BUILD_BENCH=ON
cmake --build build --parallel "$(nproc)" --target isostream-bench isostream-machine-phases
build/bench/isostream-machine-phases 30 | tee "$out/machine-phases-before.txt"
for t in 1 2; do
  build/bench/isostream-bench --threads "$t" --benchmark_color=false | tee "$out/bench-$t-threads.txt"
  # isostream and VTK alternated run by run: the ratios that survive a noisy VM
  build/bench/isostream-bench --threads "$t" --sections paired | tee "$out/paired-$t-threads.txt"
done
build/bench/isostream-bench --memory 512 | tee "$out/memory-512.txt"
build/bench/isostream-machine-phases 30 | tee "$out/machine-phases-after.txt"
