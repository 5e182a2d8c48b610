#!/usr/bin/env bash
# Runs the docker-compose topology as plain processes on this machine, with
# the same settings (deploy/isostream.env): isostreamd, one simulated
# gateway, one file watcher and the browser dashboard. Prints the dashboard's
# URL, where the live surface's PLY, GLB and PNG are, and the figures of the run.
#   deploy/run-local.sh [--duration SECONDS] [--out DIR] [--build DIR] [--dashboard-http HOST:PORT]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
duration=30
out="$root/out"
build="$root/build"
dashboard_http=""
while [ $# -gt 0 ]; do
  case "$1" in
    --duration) duration=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --build) build=$2; shift 2 ;;
    --dashboard-http) dashboard_http=$2; shift 2 ;;
    *) echo "run-local.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
mkdir -p "$out"
set -a
# shellcheck source=deploy/isostream.env
. "$here/isostream.env"
set +a
export ISOSTREAM_WATCH_OUT="$out"
[ -z "$dashboard_http" ] || export ISOSTREAM_DASHBOARD_HTTP="$dashboard_http"
metrics_url="http://127.0.0.1:${ISOSTREAM_METRICS##*:}"

pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap cleanup EXIT

"$build/server/isostreamd" > "$out/isostreamd.log" 2>&1 &
daemon=$!
pids+=("$daemon")
for _ in $(seq 100); do
  "$build/server/isostreamd" probe "$metrics_url/readyz" --timeout-ms 200 > /dev/null 2>&1 && break
  sleep 0.1
done
"$build/server/isostreamd" probe "$metrics_url/readyz" > /dev/null || { echo "isostreamd did not become ready; see $out/isostreamd.log" >&2; exit 1; }

"$build/client/isostream" watch --duration $((duration + 3)) > "$out/watch.json" 2> "$out/watch.log" &
watcher=$!
pids+=("$watcher")
# The browser dashboard (--quiet: its status goes to the page). A taken
# port is reported, not fatal: the rest of the demo runs without it.
"$build/client/isostream" dashboard --quiet --duration $((duration + 3)) 2> "$out/dashboard.log" &
pids+=("$!")
sleep 0.3
if grep -q "open http" "$out/dashboard.log"; then
  echo "dashboard: $(grep -o 'http://[^ ]*' "$out/dashboard.log" | head -n 1)  (open it in a browser while the demo runs)"
else
  echo "dashboard did not start: $(tail -n 1 "$out/dashboard.log")" >&2
fi
echo "running isostreamd + gateway + watcher + dashboard for ${duration} s (logs in $out)"
"$build/client/isostream" gateway --duration "$duration" 2> "$out/gateway.log"
wait "$watcher"
curl_metrics=$("$build/server/isostreamd" probe "$metrics_url/healthz" > /dev/null && echo ok || echo unhealthy)
kill -TERM "$daemon"
wait "$daemon" || true

echo
echo "gateway:  $(tail -n 1 "$out/gateway.log")"
echo "watcher:  $(cat "$out/watch.json")"
echo "daemon:   health $curl_metrics; $(grep -c '"lvl":"warn"' "$out/isostreamd.log" || true) warnings in $out/isostreamd.log"
echo
echo "live surface:"
echo "  PLY  $out/surface.ply"
echo "  GLB  $out/surface.glb"
echo "  PNG  $out/surface.png"
