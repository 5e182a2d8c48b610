#!/usr/bin/env bash
# Cluster mode as local processes, the topology of deploy/cluster/docker-compose.yml:
# three nats-server nodes (one JetStream cluster, R3), `isostream cluster init`
# (3 shards), three shard daemons and a standby, two gateways owning halves of
# the array, a watcher and the browser dashboard (its URL is printed). Half way
# it SIGKILLs shard 1's daemon and shows the standby taking the shard over.
#   deploy/cluster-demo.sh [--duration SECONDS] [--out DIR] [--build DIR]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
duration=30
out="$root/out/cluster"
build="$root/build"
while [ $# -gt 0 ]; do
  case "$1" in
    --duration) duration=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --build) build=$2; shift 2 ;;
    *) echo "cluster-demo.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
if [ ! -x "$build/server/isostreamd" ] || [ ! -x "$build/client/isostream" ]; then
  "$here/install-deps.sh"
  cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release
  cmake --build "$build" --parallel "$(nproc)" --target isostreamd isostream
fi
command -v nats-server >/dev/null || "$here/install-deps.sh"
rm -rf "$out"
mkdir -p "$out"
iso="$build/client/isostream"
daemon="$build/server/isostreamd"
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT

# Three NATS nodes on loopback: client ports 14222-14224, routes 16222-16224.
bus=""
for i in 0 1 2; do
  cat > "$out/nats$i.conf" <<CONF
server_name: n$i
listen: 127.0.0.1:$((14222 + i))
http: 127.0.0.1:$((18222 + i))
jetstream { store_dir: "$out/nats$i" }
cluster { name: demo, listen: 127.0.0.1:$((16222 + i)), routes: [nats://127.0.0.1:16222, nats://127.0.0.1:16223, nats://127.0.0.1:16224] }
CONF
  nats-server -c "$out/nats$i.conf" > "$out/nats$i.log" 2>&1 &
  pids+=("$!")
  bus="$bus${bus:+,}nats://127.0.0.1:$((14222 + i))"
done
for _ in $(seq 100); do
  "$iso" cluster init --bus "$bus" --shards 3 --field six-peaks --n 64 --iso 0 --brick 16 --lease-ms 2000 --replace \
    > "$out/init.log" 2>&1 && break
  sleep 0.2
done
cat "$out/init.log"

shard() {  # shard K | standby
  local which=$1 args
  if [ "$which" = standby ]; then args=(--standby); else args=(--shard "$which"); fi
  "$daemon" --bus "$bus" "${args[@]}" --publish "tcp://127.0.0.1:*" --snapshot "tcp://127.0.0.1:*" \
    --metrics "" --state-dir "$out/state-$which" > "$out/shard-$which.log" 2>&1 &
  pids+=("$!")
}
shard 0; s0=${pids[-1]}
shard 1; s1=${pids[-1]}
shard 2; s2=${pids[-1]}
shard standby
for _ in $(seq 100); do
  [ "$(grep -l 'caught up' "$out"/shard-[012].log 2>/dev/null | wc -l)" = 3 ] && break
  sleep 0.1
done

"$iso" dashboard --bus "$bus" --http 127.0.0.1:8080 --control --quiet --duration $((duration + 5)) 2> "$out/dashboard.log" &
pids+=("$!")
"$iso" watch --bus "$bus" --out "$out" --duration $((duration + 4)) --quiet > "$out/watch.json" 2> "$out/watch.log" &
watcher=$!
pids+=("$watcher")
sleep 0.5
if grep -q "open http" "$out/dashboard.log"; then
  echo "dashboard: $(grep -o 'http://[^ ]*' "$out/dashboard.log" | head -n 1)  (open it in a browser while the demo runs)"
else
  echo "dashboard did not start: $(tail -n 1 "$out/dashboard.log")" >&2
fi
echo "running 3 NATS nodes, 3 shards + a standby, 2 gateways, a watcher and the dashboard for ${duration} s (logs in $out)"
for part in 1 2; do
  "$iso" gateway --bus "$bus" --field six-peaks --n 64 --dropout 0.05 --part "$part/2" --id "gw$part" \
    --duration "$duration" --rate 100 2> "$out/gateway-$part.log" &
  pids+=("$!")
done
gateways=("${pids[-2]}" "${pids[-1]}")
sleep $((duration / 2))
echo
echo "half way: SIGKILL of shard 1's daemon (pid $s1)"
killed=$(date +%s.%N)
{ kill -KILL "$s1" && wait "$s1"; } 2>/dev/null || true
for _ in $(seq 200); do
  grep -q 'caught up' "$out/shard-standby.log" 2>/dev/null && break
  sleep 0.05
done
echo "the standby took shard 1 over in $(echo "$(date +%s.%N) - $killed" | bc | cut -c1-4) s:"
"$iso" cluster status --bus "$bus"
wait "${gateways[@]}"
wait "$watcher" || true
echo
echo "gateway 1: $(tail -n 1 "$out/gateway-1.log")"
echo "gateway 2: $(tail -n 1 "$out/gateway-2.log")"
echo "watcher:   $(cat "$out/watch.json")"
echo "live surface: $out/surface.ply, $out/surface.glb, $out/surface.png"
kill -TERM "$s0" "$s2" 2>/dev/null || true
