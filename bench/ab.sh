#!/bin/bash
# ab.sh: an A/B of two builds of isostream-extract-loop on this shared,
# noisy machine. Each round runs build A, then build B, a few calls each
# (the minimum of each), so the two of a round share the machine's state of
# that moment; the per-round ratio B/A is printed sorted, and its median.
# Run from the repository root (mri-head reads ../shared/data).
#   bench/ab.sh A_LOOP B_LOOP INPUT ESTIMATOR THREADS [warm|fresh] [ROUNDS] [CALLS] [CPUS]
# e.g. bench/ab.sh /tmp/old/bench/isostream-extract-loop build/bench/isostream-extract-loop marschner-lobb spline 2
# CPUS (default 0,1) is taskset's list: 1 pins both builds, and all their threads, to one vCPU.
set -euo pipefail
if [ $# -lt 5 ]; then
  sed -n '2,9p' "$0" >&2
  exit 2
fi
a=$1 b=$2 input=$3 estimator=$4 threads=$5 memory=${6:-warm} rounds=${7:-11} calls=${8:-4} cpus=${9:-0,1}
min_of() { taskset -c "$cpus" "$1" "$input" "$estimator" "$threads" "$memory" "$calls" | sed -n 's/.*min \([0-9.]*\) ms.*/\1/p'; }
for _ in $(seq "$rounds"); do
  ta=$(min_of "$a")
  tb=$(min_of "$b")
  awk -v a="$ta" -v b="$tb" 'BEGIN { printf "%.3f %s %s\n", b / a, a, b }'
done | sort -n | awk '{ r[NR] = $1; line = line " " $1 } END { print "B/A per round:" line; print "median B/A", r[int((NR + 1) / 2)] }'
