#!/usr/bin/env bash
# The monitoring stack against a real daemon: promtool checks the scrape
# config, the alert rules and the daemon's live /metrics; every series the
# Grafana dashboard and the alerts query exists in that output; a real
# prometheus scrapes the daemon on loopback and its HTTP API returns
# isostream_frames_accepted_total > 0 with the alert rules loaded.
#   tests/monitoring_test.sh SOURCE_DIR BUILD_DIR
# Exit 77 (skipped) when Debian's prometheus package is not installed.
set -euo pipefail
src=$(cd "$1" && pwd)
build=$2
if ! command -v promtool >/dev/null || ! command -v prometheus >/dev/null; then
  echo "SKIP: prometheus not installed"
  exit 77
fi
tmp=$(mktemp -d)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$tmp"
}
trap cleanup EXIT
# A random loopback port below the ephemeral range that binds now (as
# tests/support/process.hpp's free_tcp_port: a kernel-chosen port can be
# taken by another test's outgoing connection before the server binds it).
free_port() {
  python3 -c '
import random, socket
low = int(open("/proc/sys/net/ipv4/ip_local_port_range").read().split()[0])
for _ in range(1000):
    port = random.randrange(10000, max(11000, low))
    s = socket.socket()
    try:
        s.bind(("127.0.0.1", port))
    except OSError:
        continue
    finally:
        s.close()
    print(port)
    break'
}
fail() { echo "FAIL: $*" >&2; exit 1; }

promtool check config "$src/deploy/prometheus.yml"
promtool check rules "$src/deploy/alerts.yml"

mport=$(free_port)
"$build/server/isostreamd" --field six-peaks --n 32 --iso 0 --brick 8 --frames "ipc://$tmp/f" --publish "ipc://$tmp/p" \
  --snapshot "ipc://$tmp/s" --metrics "127.0.0.1:$mport" --log-level warn >"$tmp/daemon.log" 2>&1 &
pids+=($!)
for _ in $(seq 100); do curl -sf "http://127.0.0.1:$mport/readyz" >/dev/null && break; sleep 0.1; done
"$build/client/isostream" gateway --field six-peaks --n 32 --box 8 --rate 200 --count 100 --connect "ipc://$tmp/f" \
  --publish "ipc://$tmp/p" --snapshot "ipc://$tmp/s" --id monitor >"$tmp/gateway.log" 2>&1 || fail "gateway: $(cat "$tmp/gateway.log")"
curl -sf "http://127.0.0.1:$mport/metrics" >"$tmp/metrics.txt"
promtool check metrics <"$tmp/metrics.txt" || fail "promtool check metrics found problems in the daemon's /metrics"

# A cluster shard's /metrics too, when nats-server is here: the cluster
# alerts query series only shards expose.
if command -v nats-server >/dev/null; then
  nport=$(free_port)
  sport=$(free_port)
  nats-server -js -sd "$tmp/js" -a 127.0.0.1 -p "$nport" >"$tmp/nats.log" 2>&1 &
  pids+=($!)
  for _ in $(seq 50); do "$build/client/isostream" cluster init --bus "nats://127.0.0.1:$nport" --shards 1 --field six-peaks \
    --n 16 --iso 0 >"$tmp/init.log" 2>&1 && break; sleep 0.1; done
  "$build/server/isostreamd" --bus "nats://127.0.0.1:$nport" --shard 0 --publish "ipc://$tmp/sp" --snapshot "ipc://$tmp/ss" \
    --metrics "127.0.0.1:$sport" --log-level warn >"$tmp/shard.log" 2>&1 &
  pids+=($!)
  for _ in $(seq 100); do curl -sf "http://127.0.0.1:$sport/readyz" >/dev/null && break; sleep 0.1; done
  curl -sf "http://127.0.0.1:$sport/metrics" >"$tmp/shard-metrics.txt" || fail "shard /metrics: $(cat "$tmp/shard.log")"
  promtool check metrics <"$tmp/shard-metrics.txt" || fail "promtool check metrics found problems in a shard's /metrics"
  grep -q '^isostream_shard 0' "$tmp/shard-metrics.txt" || fail "the shard's /metrics does not name its shard"
  cat "$tmp/shard-metrics.txt" >>"$tmp/metrics.txt"
fi

# Every isostream_* series the dashboard or the alerts use is exposed.
missing=0
while read -r name; do
  grep -qE "^${name}(\{| )" "$tmp/metrics.txt" || { echo "missing from /metrics: $name"; missing=1; }
done < <(grep -ohE 'isostream_[a-z_]+' "$src/deploy/grafana/isostream.json" "$src/deploy/alerts.yml" | sort -u)
[ "$missing" = 0 ] || fail "the dashboard or alerts query series the daemon does not expose"
python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); assert d["panels"] and all(t["expr"] for p in d["panels"] for t in p["targets"])' \
  "$src/deploy/grafana/isostream.json" || fail "deploy/grafana/isostream.json is not a dashboard with queries"

# A real prometheus scraping the daemon, with the real alert rules.
pport=$(free_port)
cat >"$tmp/prometheus.yml" <<YML
global: {scrape_interval: 1s, evaluation_interval: 1s}
rule_files: ["$src/deploy/alerts.yml"]
scrape_configs:
  - job_name: isostreamd
    static_configs: [{targets: ["127.0.0.1:$mport"]}]
YML
prometheus --config.file="$tmp/prometheus.yml" --storage.tsdb.path="$tmp/tsdb" \
  --web.listen-address="127.0.0.1:$pport" >"$tmp/prometheus.log" 2>&1 &
pids+=($!)
value=""
for _ in $(seq 150); do
  value=$(curl -sf "http://127.0.0.1:$pport/api/v1/query?query=isostream_frames_accepted_total" |
    python3 -c 'import json,sys; r=json.load(sys.stdin)["data"]["result"]; print(r[0]["value"][1] if r else "")' 2>/dev/null || true)
  [ -n "$value" ] && [ "${value%%.*}" -gt 0 ] && break
  sleep 0.2
done
{ [ -n "$value" ] && [ "${value%%.*}" -gt 0 ]; } || fail "prometheus never returned isostream_frames_accepted_total > 0: $(tail -5 "$tmp/prometheus.log")"
echo "prometheus scraped isostream_frames_accepted_total = $value"
rules=$(curl -sf "http://127.0.0.1:$pport/api/v1/rules" | tee "$tmp/rules.json" | python3 -c 'import json,sys; g=json.load(sys.stdin)["data"]["groups"]; print(sum(1 for x in g for r in x["rules"] if r["health"] != "err"))')
[ "$rules" -ge 5 ] || fail "prometheus loaded $rules healthy alert rules, expected 5: $(head -c 400 "$tmp/rules.json")"
echo "prometheus loaded $rules alert rules; monitoring checks passed"
