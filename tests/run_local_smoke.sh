#!/usr/bin/env bash
# Smoke test of deploy/run-local.sh: the compose topology as processes for a
# few seconds must leave a non-empty PLY, GLB and PNG, a watcher summary
# with bricks in it, and a dashboard that followed the daemon.
set -euo pipefail
root=$1
build=$2
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
# Any free port for the dashboard: the smoke must not depend on 8080 being free.
"$root/deploy/run-local.sh" --duration 4 --out "$out" --build "$build" --dashboard-http 127.0.0.1:0
for f in surface.ply surface.glb surface.png; do
  [ -s "$out/$f" ] || { echo "missing or empty: $f" >&2; exit 1; }
done
grep -q '"bricks":[1-9]' "$out/watch.json" || { echo "watcher saw no bricks: $(cat "$out/watch.json")" >&2; exit 1; }
head -c 4 "$out/surface.glb" | grep -q glTF || { echo "surface.glb is not binary glTF" >&2; exit 1; }
grep -q "following the daemon" "$out/dashboard.log" || { echo "the dashboard did not follow the daemon: $(cat "$out/dashboard.log")" >&2; exit 1; }
echo "run-local smoke: ok"
