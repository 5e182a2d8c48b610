#!/usr/bin/env bash
# `isostream extract` on every shared volume and every built-in field, each
# PLY (and one GLB) read back with VTK's readers: the counts must agree with
# what extract printed. Needs build/ and python3-vtk9.
#   tools/check_extract_all.sh [DATA_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
data=${1:-../shared/data}
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
bin=build/client/isostream
fail=0
check() {  # name, then extract arguments
  local name=$1; shift
  local err="$out/$name.err"
  "$bin" extract "$@" -o "$out/$name.ply" 2> "$err"
  local v t
  v=$(awk '/^vertices/{print $2}' "$err"); t=$(awk '/^triangles/{print $2}' "$err")
  local got
  got=$(tools/check_mesh_files.py "$out/$name.ply")
  if [[ "$got" == *"vertices $v triangles $t" ]]; then
    echo "ok   $name: vertices $v triangles $t (VTK agrees)"
  else
    echo "FAIL $name: extract said $v/$t, VTK read: $got"; fail=1
  fi
}
for f in "$data"/*; do
  base=$(basename "$f")
  case "$base" in
    README.md) continue ;;
    *lobster*) iso=60 ;; *teapot*) iso=50 ;; *mri_head*) iso=30 ;; *lidc2*) iso=20 ;;
    *headsq*) iso=500 ;; *HeadMR*) iso=40 ;; *itk*) iso=30 ;; *) iso=50 ;;
  esac
  check "$base" "$f" --iso "$iso" --sparse
done
for field in marschner-lobb genus3 peaks six-peaks flower sphere; do
  check "$field" --field "$field" --n 64 --iso 0 --sparse
done
"$bin" extract --field genus3 --n 64 --iso 0 -o "$out/genus3.glb" 2> "$out/glb.err"
echo "glb: $(tools/check_mesh_files.py "$out/genus3.glb") (extract: $(awk '/^vertices/{v=$2} /^triangles/{t=$2} END{print v"/"t}' "$out/glb.err"))"
exit $fail
