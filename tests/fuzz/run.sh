#!/usr/bin/env bash
# Builds the libFuzzer targets with clang (ASan + UBSan) in build-fuzz/ and
# runs each for SECONDS (default 30) on a scratch copy of its committed seed
# corpus (tests/fuzz/corpus/TARGET), printing executions and coverage. A
# crash fails the run and leaves its input in build-fuzz/artifacts/.
#   tests/fuzz/run.sh [SECONDS]        (CI: 30; the note's figures: 600)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
seconds=${1:-30}
build=${ISOSTREAM_FUZZ_BUILD_DIR:-$root/build-fuzz}
targets=(fuzz_frame_decoder fuzz_wire_decoders fuzz_volume_reader fuzz_config_file fuzz_certificate fuzz_extraction)

mkdir -p "$build"
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_CXX_COMPILER="${CXX_FUZZ:-clang++-14}" -DCMAKE_BUILD_TYPE=fuzz -DISOSTREAM_FUZZ=ON \
  -DISOSTREAM_BUILD_TESTS=OFF -DISOSTREAM_BUILD_BENCH=OFF > "$build/configure.log" 2>&1 ||
  { cat "$build/configure.log"; exit 1; }
cmake --build "$build" --parallel "$(nproc)" --target "${targets[@]}"
mkdir -p "$build/artifacts"
status=0
for t in "${targets[@]}"; do
  work=$(mktemp -d)
  cp -r "$root/tests/fuzz/corpus/$t/." "$work/"
  log="$build/$t.log"
  if ! "$build/tests/fuzz/$t" "$work" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -max_len=65536 \
      -print_final_stats=1 -artifact_prefix="$build/artifacts/$t-" > "$log" 2>&1; then
    echo "fuzz: $t FAILED (input in $build/artifacts/, log $log):"
    grep -m 20 -E "ERROR|SUMMARY|#[0-9]+ " "$log" | tail -n 20
    status=1
  fi
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -n 1)
  cov=$(grep -oE 'cov: [0-9]+ ft: [0-9]+' "$log" | tail -n 1)
  echo "fuzz: $t ${seconds} s: ${execs:-?} executions, ${cov:-no coverage line}, corpus $(find "$work" -type f | wc -l) inputs"
  rm -rf "$work"
done
exit "$status"
