#!/usr/bin/env bash
# The Debian packages as a user gets them: cpack -G DEB from a release build,
# then, in a fresh debian:bookworm-slim container (podman; the stand-in of
# podman-env.sh), `apt-get install ./isostreamd_*.deb ./isostream_*.deb
# ./isostream-dev_*.deb` with their dependencies from Debian's mirror, and
# checks what each package promises: the unit passes `systemd-analyze
# verify`; the daemon, started as the unit starts it (its ExecStart, as its
# User), is ready, keeps its state in /var/lib/isostream owned by that user,
# and takes frames from the installed `isostream gateway`, whose surface the
# installed `isostream watch` saves; a C++ project outside the tree
# (examples/cpp) builds against the installed SDK and exchanges a surface
# with that daemon; removing the daemon's package stops nothing it should not
# and keeps the state.
#   deploy/package-test.sh [BUILD_DIR]   (as root; default build, configured Release)
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
build=${1:-build}
work=$(mktemp -d /tmp/isostream-package-test.XXXXXX)
t0=$(date +%s)
step() { echo "package-test: [$(( $(date +%s) - t0 )) s] $*"; }
fail() { echo "package-test: FAILED: $*" >&2; exit 1; }
trap 'rm -rf "$work"' EXIT
# shellcheck source=deploy/podman-env.sh
. "$root/deploy/podman-env.sh"
podman_env
base_image

step "cpack -G DEB from $build"
(cd "$build" && cpack -G DEB -B "$work/debs" > "$work/cpack.log" 2>&1) || { tail -n 30 "$work/cpack.log"; fail "cpack"; }
rm -rf "$work/debs/_CPack_Packages"
step "built: $(basename -a "$work"/debs/*.deb | tr '\n' ' ')"

cat > "$work/inside.sh" <<'INSIDE'
set -euo pipefail
say() { echo "package-test (container): $*"; }
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
# The three packages and their dependencies; systemd for systemd-analyze, curl
# for the probe, a compiler and CMake for the SDK user's project.
apt-get install -y -qq --no-install-recommends /debs/isostreamd_*.deb /debs/isostream_*.deb /debs/isostream-dev_*.deb \
  systemd curl g++ cmake ninja-build > /tmp/apt.log 2>&1 || { tail -n 30 /tmp/apt.log; exit 1; }
say "installed: $(dpkg-query -W -f='${Package} ${Version}\n' isostreamd isostream isostream-dev | tr '\n' ';')"
unit=/usr/lib/systemd/system/isostreamd.service
systemd-analyze verify "$unit"
say "systemd-analyze verify $unit: clean"
getent passwd isostream > /dev/null
[ "$(stat -c %U /var/lib/isostream)" = isostream ] || { echo "/var/lib/isostream not the service user's"; exit 1; }
dpkg-query -W -f='${Conffiles}\n' isostreamd | grep -q /etc/isostream/isostreamd.toml
# As the unit starts it: its ExecStart, as its User.
exec_start=$(sed -n 's/^ExecStart=//p' "$unit")
user=$(sed -n 's/^User=//p' "$unit")
# shellcheck disable=SC2086  # the unit's command line, split as systemd splits it
runuser -u "$user" -- $exec_start > /tmp/daemon.log 2>&1 &
daemon=$!
for _ in $(seq 100); do curl -sf --max-time 1 http://127.0.0.1:9100/readyz > /dev/null && break; sleep 0.1; done
curl -sf http://127.0.0.1:9100/readyz > /dev/null || { tail -n 20 /tmp/daemon.log; exit 1; }
[ "$(stat -c %U /var/lib/isostream/data.mdb)" = isostream ] || { echo "the store is not the service user's"; exit 1; }
say "daemon ready as $user ($exec_start)"
isostream gateway --field six-peaks --n 64 --count 64 --rate 0 --id pkg-gw > /tmp/gw.log 2>&1 || { tail /tmp/gw.log; exit 1; }
isostream watch --out /tmp --name surface --interval 0 --idle-exit 1 --no-glb --no-png --quiet > /tmp/watch.log 2>&1
faces=$(head -c 4096 /tmp/surface.ply | tr -c '[:print:]\n' '.' | sed -n 's/^element face //p')
[ "${faces:-0}" -gt 1000 ] || { echo "isostream watch saved ${faces:-no} triangles"; exit 1; }
say "isostream gateway -> isostreamd -> isostream watch: $faces triangles"
# A C++ project outside the tree, against the installed SDK.
cmake -S /examples/cpp -B /tmp/examples -G Ninja -DCMAKE_BUILD_TYPE=Release > /tmp/ex.log 2>&1 || { tail -n 30 /tmp/ex.log; exit 1; }
cmake --build /tmp/examples > /tmp/ex.log 2>&1 || { tail -n 30 /tmp/ex.log; exit 1; }
/tmp/examples/example_gateway tcp://127.0.0.1:5558 tcp://127.0.0.1:5557 tcp://127.0.0.1:5556 64 64 64
sub=$(/tmp/examples/example_subscriber tcp://127.0.0.1:5557 tcp://127.0.0.1:5556 1)
say "SDK examples built against /usr and run: $sub"
kill "$daemon"
wait "$daemon" || true
dpkg -r isostreamd > /dev/null
[ ! -e "$unit" ] && [ -e /var/lib/isostream/data.mdb ] || { echo "remove: the unit stayed or the state went"; exit 1; }
say "dpkg -r isostreamd: unit gone, state kept"
INSIDE

step "installing them into a fresh $base container"
timeout 900 podman run --rm --network host -v "$work/debs:/debs:ro" -v "$root/examples:/examples:ro" \
  -v "$work/inside.sh:/inside.sh:ro" "$base" bash /inside.sh || fail "inside the container"
step "PASSED in $(( $(date +%s) - t0 )) s"
