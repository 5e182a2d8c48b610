#!/usr/bin/env bash
# Builds deploy/Dockerfile and runs deploy/docker-compose.yml, then
# deploy/cluster/docker-compose.yml (three NATS nodes over TLS with users,
# three shards and a standby: a SIGKILLed shard is taken over), for real, with
# Debian's podman standing in for Docker (docker-compose 1.29 talks to
# podman's API socket), and checks what a user of the stack depends on:
# every service up, the daemon healthy, frames accepted growing, the
# watcher's files written into a fresh named volume, a SIGKILLed daemon
# restarted by the restart policy with its state intact (same epoch, streams
# restored), and `down` within the grace period with exit code 0 for every
# service. Nothing is pulled: the base image is made here with mmdebstrap
# from Debian's mirror, and docker.io is blocked so an accidental pull fails
# at once. Bounded in time; removes only what it made.
#   deploy/container-test.sh            (as root; CI runs it from .ci/run)
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
project=isostream-ci
work=$(mktemp -d /tmp/isostream-container-test.XXXXXX)
sock="$work/podman.sock"
t0=$(date +%s)
step() { echo "container-test: [$(( $(date +%s) - t0 )) s] $*"; }
# On a failure, the last log lines of the services named in $diag.
diag=""
fail() {
  echo "container-test: FAILED: $*" >&2
  for c in $diag; do
    echo "--- last lines of $c's log ---" >&2
    podman logs --tail 40 "$c" >&2 2>&1 || true
  done
  exit 1
}

# --- podman and its configuration, kept in $work (nothing system-wide) ---
# shellcheck source=deploy/podman-env.sh
. "$root/deploy/podman-env.sh"
podman_env
export DOCKER_HOST="unix://$sock" COMPOSE_PROJECT_NAME=$project
compose=(docker-compose -f "$root/deploy/docker-compose.yml")

service_pid=
cleanup() {
  set +e
  if [ -n "$service_pid" ]; then
    timeout 120 "${compose[@]}" down -v --timeout 20 > /dev/null 2>&1
    kill "$service_pid" 2> /dev/null
    wait "$service_pid" 2> /dev/null
  fi
  podman ps -a --filter "label=com.docker.compose.project=$project" -q | xargs -r podman rm -f > /dev/null 2>&1
  podman volume ls -q --filter "label=com.docker.compose.project=$project" | xargs -r podman volume rm -f > /dev/null 2>&1
  rm -rf "$work"
  return 0
}
trap cleanup EXIT

# --- a local debian:bookworm-slim stand-in ---
base_image

# --- the image ---
step "building isostream:dev from deploy/Dockerfile"
build_t0=$(date +%s)
timeout 1800 podman build --quiet --pull=never --network host --format docker -f deploy/Dockerfile -t isostream:dev . > /dev/null
step "image built in $(( $(date +%s) - build_t0 )) s: $(podman image inspect isostream:dev --format '{{.Size}}') bytes (base $(podman image inspect "$base" --format '{{.Size}}') bytes)"

# --- the compose stack ---
podman system service --time=0 "unix://$sock" > "$work/podman-service.log" 2>&1 &
service_pid=$!
for _ in $(seq 100); do [ -S "$sock" ] && break; sleep 0.1; done
[ -S "$sock" ] || fail "podman's API socket did not appear"

daemon_container() { podman ps -q --filter "label=com.docker.compose.project=$project" --filter "label=com.docker.compose.service=isostreamd" | head -n 1; }
# Without systemd podman never runs healthchecks itself: run every running
# container's (the daemon's, which compose waits for, and the dashboard's;
# containers without one just refuse) every 2 s.
healthchecks() {
  while :; do
    for c in $(podman ps -q --filter "label=com.docker.compose.project=$project" --filter status=running); do
      podman healthcheck run "$c" > /dev/null 2>&1 || true
    done
    sleep 2
  done
}
healthchecks &
health_pid=$!
trap 'kill "$health_pid" 2> /dev/null || true; cleanup' EXIT

# The watcher's volume made beforehand the way Docker makes a fresh named
# volume: empty and owned by root. The image's /data/out (owned by the
# runtime user) is copied up into it on first mount, owner included.
podman volume create --label "com.docker.compose.project=$project" --label com.docker.compose.volume=surfaces \
  "${project}_surfaces" > /dev/null
step "fresh volume ${project}_surfaces, owner $(stat -c %u:%g "$(podman volume inspect "${project}_surfaces" --format '{{.Mountpoint}}')")"

# Our services only: prometheus and grafana come from their official images
# on docker.io, which this machine cannot reach (deploy/prometheus.yml,
# alerts.yml and the Grafana dashboard are tested by tests/monitoring_test.sh
# against Debian's prometheus instead).
services=(isostreamd gateway-1 gateway-2 watch dashboard)
step "docker-compose up ${services[*]}"
timeout 300 "${compose[@]}" up -d --no-build "${services[@]}" > "$work/up.log" 2>&1 || { cat "$work/up.log"; fail "compose up"; }

metrics() { curl -sf --max-time 3 http://127.0.0.1:9100/metrics; }
series() { metrics | awk -v n="$1" '$1 == n { print $2 }'; }
wait_for() {  # wait_for SECONDS DESCRIPTION COMMAND...
  local until=$(( $(date +%s) + $1 )) what=$2
  shift 2
  until "$@"; do [ "$(date +%s)" -lt "$until" ] || fail "$what"; sleep 1; done
}

all_running() {
  for s in "${services[@]}"; do
    [ "$(podman ps -q --filter "label=com.docker.compose.service=$s" --filter "label=com.docker.compose.project=$project" --filter status=running | wc -l)" -ge 1 ] || return 1
  done
}
wait_for 60 "every service running" all_running
step "all ${#services[@]} services running"
healthy() { [ "$(podman inspect "$(daemon_container)" --format '{{.State.Health.Status}}')" = healthy ]; }
wait_for 60 "daemon healthy" healthy
step "daemon healthy"

accepted_grows() {
  local a b
  a=$(series isostream_frames_accepted_total); sleep 2; b=$(series isostream_frames_accepted_total)
  [ -n "$a" ] && [ -n "$b" ] && [ "$b" -gt "$a" ] && [ "$a" -gt 0 ]
}
wait_for 60 "frames accepted growing in /metrics" accepted_grows
step "frames accepted growing: $(series isostream_frames_accepted_total)"

watch_container=$(podman ps -q --filter "label=com.docker.compose.service=watch" --filter "label=com.docker.compose.project=$project" | head -n 1)
files_written() { podman exec "$watch_container" test -s /data/out/surface.ply -a -s /data/out/surface.png; }
wait_for 90 "the watcher's files in the surfaces volume" files_written
volume=$(podman volume ls -q --filter "label=com.docker.compose.project=$project" | grep surfaces | head -n 1)
step "watcher wrote surface.ply and surface.png into volume $volume (owner of its root: $(stat -c %u:%g "$(podman volume inspect "$volume" --format '{{.Mountpoint}}')"))"

# The browser dashboard: its page, three.js from the image's libjs-three,
# and the surface over its WebSocket (the first message is the JSON state).
page_served() {
  curl -sf --max-time 3 http://127.0.0.1:8080/ | grep -q 'isostream dashboard' &&
    curl -sf --max-time 3 -o /dev/null http://127.0.0.1:8080/three/three.min.js
}
until_page=$(( $(date +%s) + 60 ))
until page_served; do
  if [ "$(date +%s)" -ge "$until_page" ]; then
    podman logs "$(podman ps -a -q --filter "label=com.docker.compose.project=$project" --filter "label=com.docker.compose.service=dashboard" | head -n 1)" > "$work/dashboard.log" 2>&1 || true
    fail "the dashboard page on port 8080 (its last lines: $(tail -n 3 "$work/dashboard.log" | tr -c '[:print:]' ' '))"
  fi
  sleep 1
done
dashboard_healthy() { [ "$(podman inspect "$(podman ps -q --filter "label=com.docker.compose.project=$project" --filter "label=com.docker.compose.service=dashboard" | head -n 1)" --format '{{.State.Health.Status}}')" = healthy ]; }
wait_for 60 "dashboard healthy" dashboard_healthy
state=$(curl -s --max-time 3 --http1.1 -H 'Connection: Upgrade' -H 'Upgrade: websocket' -H 'Sec-WebSocket-Version: 13' \
  -H 'Sec-WebSocket-Key: aXNvc3RyZWFtLXRlc3Q9PQ==' http://127.0.0.1:8080/ws --output - 2>/dev/null | head -c 4000 | tr -c '[:print:]' '.' || true)
case "$state" in *'"type":"state"'*) ;; *) fail "no surface state on the dashboard's WebSocket: $state" ;; esac
step "dashboard serves its page, three.js and the surface over WebSocket"

# CURVE is on in compose: every service above got in with its key from the
# keygen volume; a client without one is refused and counted.
# The log goes to a file first: `podman logs | grep -q` under pipefail fails
# when grep stops at an early match and podman then writes into the closed
# pipe (SIGPIPE), which a long log makes likely.
podman logs "$(daemon_container)" > "$work/daemon.log" 2>&1 || true
grep -q '"CURVE on: ' "$work/daemon.log" ||
  fail "the daemon did not log CURVE on ($(wc -l < "$work/daemon.log") log lines; last: $(tail -n 3 "$work/daemon.log" | tr -c '[:print:]' ' '))"
# Up to three keyless attempts, each a fresh connection: one CI run counted
# none after the first (its client output was not kept), so each attempt's
# output is kept and shown if none is counted, and the step says which
# attempt was.
keyless_counted() { [ "$(series 'isostream_auth_failures_total{socket="snapshot",reason="handshake"}')" -ge 1 ] 2>/dev/null; }
counted_after=0
for attempt in 1 2 3; do
  if podman exec "$watch_container" isostream control --snapshot tcp://isostreamd:5556 --iso 1 > "$work/nokey-$attempt.log" 2>&1; then
    fail "a Control without a CURVE key was answered"
  fi
  for _ in $(seq 10); do
    if keyless_counted; then counted_after=$attempt; break 2; fi
    sleep 1
  done
done
if [ "$counted_after" -eq 0 ]; then
  podman logs "$(daemon_container)" > "$work/daemon.log" 2>&1 || true
  fail "the keyless client counted in isostream_auth_failures_total (3 attempts; the client said: $(tail -q -n 2 "$work"/nokey-*.log | tr -c '[:print:]' ' '); daemon log lines on handshakes: $(grep -c 'reason=handshake' "$work/daemon.log"); auth series: $(metrics | grep auth_failures | tr '\n' ' ')"
fi
step "CURVE on: every service admitted by key; a client without one refused ($(series 'isostream_auth_failures_total{socket="snapshot",reason="handshake"}') handshakes counted, after attempt $counted_after)"

# --- kill -9 the daemon: the restart policy brings it back with its state ---
epoch=$(series isostream_epoch)
[ -n "$epoch" ] || fail "no epoch in /metrics"
# A crash, not a stop: SIGKILL the isostreamd process itself (the child of
# the container's init) from the host. `podman kill` would count as stopped
# by the user, which unless-stopped does not restart.
old=$(daemon_container)
init_pid=$(podman inspect "$old" --format '{{.State.Pid}}')
daemon_pid=$(pgrep -P "$init_pid" -x isostreamd || true)
[ -n "$daemon_pid" ] || fail "no isostreamd process under the daemon container's init ($init_pid)"
kill -KILL "$daemon_pid"
step "isostreamd (pid $daemon_pid) SIGKILLed (epoch $epoch)"
restarted() {
  local c now
  c=$(daemon_container)
  [ -n "$c" ] || return 1
  now=$(series isostream_epoch)
  [ -n "$now" ] && [ "$(series isostream_ready)" = 1 ]
}
wait_for 90 "the daemon restarted by its restart policy" restarted
[ "$(series isostream_epoch)" = "$epoch" ] || fail "epoch changed across the restart: state lost"
[ "$(series isostream_gateway_streams)" -ge 1 ] || fail "no gateway streams restored"
wait_for 60 "frames accepted again after the restart" accepted_grows
step "daemon back with epoch $(series isostream_epoch) and $(series isostream_gateway_streams) streams restored; frames flowing"

# --- down: every service stops within the grace period, exit code 0 ---
kill "$health_pid" 2> /dev/null || true
step "docker-compose stop"
stop_t0=$(date +%s)
timeout 120 "${compose[@]}" stop --timeout 20 > "$work/stop.log" 2>&1 || { cat "$work/stop.log"; fail "compose stop"; }
stop_s=$(( $(date +%s) - stop_t0 ))
codes=""
for s in "${services[@]}"; do
  c=$(podman ps -a -q --filter "label=com.docker.compose.project=$project" --filter "label=com.docker.compose.service=$s" | head -n 1)
  codes+="$s=$(podman inspect "$c" --format '{{.State.ExitCode}}') "
done
step "stopped in $stop_s s; exit codes: $codes"
[ "$stop_s" -le 25 ] || fail "stop took longer than the 20 s grace period"
for s in "${services[@]}"; do
  echo "$codes" | grep -qw "$s=0" || fail "$s did not exit 0 ($codes)"
done
timeout 120 "${compose[@]}" down -v --timeout 20 > /dev/null 2>&1 || fail "compose down"
left=$(podman ps -a -q --filter "label=com.docker.compose.project=$project" | wc -l)
[ "$left" -eq 0 ] || fail "$left containers left after down"
step "down: no containers left"

# --- the cluster compose file: three NATS nodes, three shards and a standby ---
step "building isostream-nats:dev from deploy/cluster/Dockerfile.nats"
timeout 900 podman build --quiet --pull=never --network host --format docker -f deploy/cluster/Dockerfile.nats \
  -t isostream-nats:dev deploy/cluster > /dev/null
cproject=isostream-ci-cluster
ccompose=(docker-compose -p "$cproject" -f "$root/deploy/cluster/docker-compose.yml")
cservices=(nats-0 nats-1 nats-2 shard-0 shard-1 shard-2 standby gateway-1 gateway-2 dashboard)
trap 'kill "$health_pid" 2> /dev/null || true; timeout 120 "${ccompose[@]}" down -v --timeout 20 > /dev/null 2>&1; cleanup' EXIT
project=$cproject  # for healthchecks() and the filters below
healthchecks &
health_pid=$!
step "docker-compose up (cluster) ${cservices[*]}"
timeout 300 "${ccompose[@]}" up -d --no-build "${cservices[@]}" > "$work/cup.log" 2>&1 || { cat "$work/cup.log"; fail "cluster compose up"; }
container_of() { podman ps -q --filter "label=com.docker.compose.project=$cproject" --filter "label=com.docker.compose.service=$1" | head -n 1; }
cluster_running() {
  for s in "${cservices[@]}"; do [ -n "$(container_of "$s")" ] || return 1; done
}
wait_for 90 "every cluster service running" cluster_running
step "all ${#cservices[@]} cluster services running (secrets and cluster-init ran once)"
shards_healthy() {
  for s in shard-0 shard-1 shard-2; do
    [ "$(podman inspect "$(container_of "$s")" --format '{{.State.Health.Status}}')" = healthy ] || return 1
  done
}
until_healthy=$(( $(date +%s) + 120 ))
until shards_healthy; do
  if [ "$(date +%s)" -ge "$until_healthy" ]; then
    for s in shard-0 shard-1 shard-2 standby; do
      podman logs "$(container_of "$s")" > "$work/$s.log" 2>&1 || true
      echo "container-test: $s: $(tail -n 3 "$work/$s.log" | tr -c '[:print:]' ' ')" >&2
    done
    fail "the three shards healthy (ready on the bus)"
  fi
  sleep 1
done
step "shards 0, 1, 2 healthy"
# cluster status as an operator, from inside the dashboard's container (its image has the CLI and the secrets).
status() {
  podman exec "$(container_of dashboard)" sh -c '. /secrets/passwords.env; isostream cluster status --json --bus tls://nats-0:4222,tls://nats-1:4222,tls://nats-2:4222 --bus-ca /secrets/ca.pem --bus-user operator --bus-password "$ISO_OPERATOR_PASSWORD"' 2>&1
}
frames_flow() {
  local a b
  a=$(status | grep -oE '"stream_last_seq":[0-9]+' | cut -d: -f2 | paste -sd+ | bc); sleep 3
  b=$(status | grep -oE '"stream_last_seq":[0-9]+' | cut -d: -f2 | paste -sd+ | bc)
  [ -n "$a" ] && [ -n "$b" ] && [ "$b" -gt "$a" ]
}
wait_for 90 "frame pieces growing in the shards' streams" frames_flow
step "gateways' pieces flowing over TLS, as users gateway/shard/subscriber: $(status)"
page_served_cluster() { curl -sf --max-time 3 http://127.0.0.1:8080/ | grep -q 'isostream dashboard'; }
wait_for 60 "the cluster dashboard page on port 8080" page_served_cluster
cstate=$(curl -s --max-time 3 --http1.1 -H 'Connection: Upgrade' -H 'Upgrade: websocket' -H 'Sec-WebSocket-Version: 13' \
  -H 'Sec-WebSocket-Key: aXNvc3RyZWFtLXRlc3Q9PQ==' http://127.0.0.1:8080/ws --output - 2>/dev/null | head -c 4000 | tr -c '[:print:]' '.' || true)
case "$cstate" in *'"type":"state"'*) ;; *) fail "no surface state on the cluster dashboard's WebSocket: $cstate" ;; esac
step "the dashboard serves every shard's union over its WebSocket"
# Shard 1's machine is lost: its container SIGKILLed (podman does not
# restart a container it killed; a daemon that crashed and came back would
# race the standby for the lapsed lease, and either may win). The standby
# takes the lease and advertises shard 1.
owner_of_1() { status | grep -oE '\{"shard":1,"lease":"[^"]*"' | sed 's/.*"lease":"//; s/"$//'; }
before=$(owner_of_1)
s1=$(container_of shard-1)
sb=$(container_of standby)
diag="$s1 $sb"
podman kill --signal KILL "$s1" > /dev/null || fail "podman kill shard-1"
killed=$(date +%s)
taken_over() { case "$(owner_of_1)" in standby:*) return 0 ;; *) return 1 ;; esac; }
wait_for 60 "the standby taking over shard 1 (owner was $before)" taken_over
step "shard-1's container SIGKILLed; the standby owns shard 1 after $(( $(date +%s) - killed )) s: $(owner_of_1)"
echo "  shard-1: $(podman inspect "$s1" --format 'status {{.State.Status}}, restarts {{.RestartCount}}')" >&2
podman logs "$sb" 2>&1 | grep -E "lease|caught up|takes stream" | tail -n 4 | sed 's/^/  standby: /' >&2
wait_for 60 "pieces still flowing after the takeover" frames_flow
# The machine back: shard-1's daemon finds its shard served and waits.
podman start "$s1" > /dev/null || fail "podman start shard-1"
waits_for_lease() { podman logs "$s1" 2>&1 | grep -q "held by another daemon"; }
wait_for 60 "shard-1, started again, waiting for the standby's lease" waits_for_lease
case "$(owner_of_1)" in standby:*) ;; *) fail "shard 1 changed hands when shard-1 came back: $(owner_of_1)" ;; esac
step "shard-1 started again: it waits while the standby serves shard 1"
diag=""
kill "$health_pid" 2> /dev/null || true
step "docker-compose stop (cluster)"
stop_t0=$(date +%s)
timeout 120 "${ccompose[@]}" stop --timeout 20 > "$work/cstop.log" 2>&1 || { cat "$work/cstop.log"; fail "cluster compose stop"; }
stop_s=$(( $(date +%s) - stop_t0 ))
codes=""
for s in "${cservices[@]}"; do
  c=$(podman ps -a -q --filter "label=com.docker.compose.project=$cproject" --filter "label=com.docker.compose.service=$s" | head -n 1)
  codes+="$s=$(podman inspect "$c" --format '{{.State.ExitCode}}') "
done
step "cluster stopped in $stop_s s; exit codes: $codes"
for s in "${cservices[@]}"; do
  if ! echo "$codes" | grep -qw "$s=0"; then
    podman logs "$(podman ps -a -q --filter "label=com.docker.compose.project=$cproject" --filter "label=com.docker.compose.service=$s" | head -n 1)" > "$work/$s.log" 2>&1 || true
    fail "$s did not exit 0 ($codes); its last lines: $(tail -n 5 "$work/$s.log" | tr -c '[:print:]' ' ')"
  fi
done
timeout 120 "${ccompose[@]}" down -v --timeout 20 > /dev/null 2>&1 || fail "cluster compose down"
step "PASSED in $(( $(date +%s) - t0 )) s"
