#!/bin/bash
# The C++ SDK as a user outside this tree gets it: `cmake --install` of the
# dev component into a fresh prefix, examples/cpp configured against that
# prefix only (find_package(isostream CONFIG)), built, and run against a real
# isostreamd: the example gateway's frames are all acknowledged and applied,
# and the example subscriber's surface has the triangles `isostream watch`
# saves from the same daemon.
# Usage: sdk_test.sh BUILD_DIR SOURCE_DIR WORK_DIR
set -euo pipefail
build=$1 src=$2 work=$3
rm -rf "$work"
mkdir -p "$work"
fail() { echo "sdk_test: FAILED: $*" >&2; [ -f "$work/daemon.log" ] && tail -n 20 "$work/daemon.log" >&2; exit 1; }

cmake --install "$build" --prefix "$work/prefix" --component dev > "$work/install.log" || fail "install: $(cat "$work/install.log")"
[ -f "$work/prefix/lib/cmake/isostream/isostreamConfig.cmake" ] || fail "no CMake package installed"
[ ! -e "$work/prefix/include/isostream/huge_pages.hpp" ] || fail "an internal header was installed"
cmake -S "$src/examples/cpp" -B "$work/examples" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_PREFIX_PATH="$work/prefix" -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF > "$work/configure.log" 2>&1 ||
  fail "configure: $(tail -n 30 "$work/configure.log")"
grep -q "$work/prefix/include" "$work/examples/build.ninja" || fail "the examples do not use the installed headers"
! grep -q "$src/core/include\|$src/proto/include" "$work/examples/build.ninja" || fail "the examples reach into the source tree"
cmake --build "$work/examples" > "$work/build.log" 2>&1 || fail "build: $(tail -n 30 "$work/build.log")"

# ipc paths are limited to 107 bytes, and a build folder can be deep: sockets get a short folder
sockets=$(mktemp -d /tmp/isosdk.XXXXXX)
ep="ipc://$sockets"
"$build/server/isostreamd" --dims 40 32 24 --iso 0 --brick 8 --tick-ms 5 --frames "$ep/f" --publish "$ep/p" \
  --snapshot "$ep/s" --metrics "" --log-level warn > "$work/daemon.log" 2>&1 &
daemon=$!
trap 'kill $daemon 2> /dev/null || true; rm -rf "$sockets"' EXIT
out=$("$work/examples/example_gateway" "$ep/f" "$ep/p" "$ep/s" 40 32 24) || fail "example_gateway: $out"
echo "gateway: $out"
frames=$(( 5 * 4 * 3 ))
[[ "$out" == *"acknowledged up to $frames, daemon applied $frames"* ]] || fail "expected $frames frames applied: $out"
sub=$("$work/examples/example_subscriber" "$ep/p" "$ep/s" 1) || fail "example_subscriber: $sub"
echo "subscriber: $sub"
"$build/client/isostream" watch --publish "$ep/p" --snapshot "$ep/s" --out "$work" --name watch --interval 0 \
  --idle-exit 1 --no-glb --no-png --quiet > "$work/watch.log" 2>&1 || fail "isostream watch: $(cat "$work/watch.log")"
faces=$(head -c 4096 "$work/watch.ply" | tr -c '[:print:]\n' '.' | sed -n 's/^element face //p')
triangles=$(sed -n 's/.* \([0-9]*\) triangles$/\1/p' <<< "$sub")
if [ -z "$triangles" ] || [ "$triangles" -le 1000 ]; then fail "the subscriber holds no real surface: $sub"; fi
[ "$triangles" = "$faces" ] || fail "subscriber $triangles triangles, isostream watch $faces"
echo "sdk_test: passed: $frames frames, $triangles triangles in both subscribers"
