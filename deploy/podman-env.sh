# shellcheck shell=bash disable=SC2154  # $work, step and fail are the sourcing script's
# podman-env.sh: what the container tests share (sourced by
# deploy/container-test.sh and deploy/package-test.sh, which define $work,
# step and fail): Debian's podman configured in $work (nothing
# system-wide), and a local debian:bookworm-slim made with mmdebstrap, so
# nothing is pulled from a registry.

# podman, runc and the rest installed; CONTAINERS_CONF and
# CONTAINERS_REGISTRIES_CONF pointing at files in $work.
podman_env() {
  step "installing podman, runc, mmdebstrap"
  pkgs=(podman runc catatonit netavark aardvark-dns iptables mmdebstrap docker-compose curl)
  missing=()
  for p in "${pkgs[@]}"; do dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p"); done
  if [ "${#missing[@]}" -gt 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${missing[@]}" > /dev/null
  fi
  # Facts about this machine kind: hybrid cgroups (crun refuses them: runc),
  # no systemd (cgroupfs, file events; healthchecks are run by hand below),
  # RLIMIT_NOFILE capped at 20000 for root. netavark + aardvark-dns: compose's
  # network, with the services reachable by name.
  cat > "$work/containers.conf" <<'EOF'
[containers]
default_ulimits = ["nofile=20000:20000", "nproc=32768:32768"]
[network]
network_backend = "netavark"
[engine]
runtime = "runc"
cgroup_manager = "cgroupfs"
events_logger = "file"
EOF
  cat > "$work/registries.conf" <<'EOF'
unqualified-search-registries = []
[[registry]]
location = "docker.io"
blocked = true
EOF
  export CONTAINERS_CONF="$work/containers.conf" CONTAINERS_REGISTRIES_CONF="$work/registries.conf"
}

# $base: docker.io/library/debian:bookworm-slim, made here when missing.
base_image() {
  base=docker.io/library/debian:bookworm-slim
  if ! podman image exists "$base"; then
    step "making $base with mmdebstrap --variant=minbase"
    mirror=$(sed -n 's/^URIs: *//p' /etc/apt/sources.list.d/debian.sources 2> /dev/null | head -n 1)
    mirror=${mirror:-http://deb.debian.org/debian}
    # Like Docker's slim images: no docs, man pages or apt lists. ($1 is
    # mmdebstrap's, expanded by the hook, not here.)
    # shellcheck disable=SC2016
    timeout 900 mmdebstrap --quiet --variant=minbase \
      --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/doc/*' \
      --dpkgopt='path-include=/usr/share/doc/*/copyright' --dpkgopt='path-exclude=/usr/share/locale/*' \
      --customize-hook='rm -rf "$1"/var/lib/apt/lists/* "$1"/var/cache/apt/*.bin' \
      bookworm "$work/base.tar" "deb $mirror bookworm main" "deb $mirror bookworm-updates main"
    podman import --quiet "$work/base.tar" "$base" > /dev/null
    rm -f "$work/base.tar"
  fi
}
