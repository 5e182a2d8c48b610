#!/bin/sh
# Makes the CURVE keys of a deployment in DIR (default deploy/keys; in the
# image it is isostream-make-keys, which compose's one-shot `keygen` service
# runs into a named volume the other services mount read-only):
#   DIR/server.key[_secret]                the daemon's pair
#   DIR/NAME.key[_secret]                  one pair per client
#   DIR/gateways/ subscribers/ operators/  the public halves the daemon allows
# Existing keys are kept (run it again after adding a name); a key removed
# from an allowlist folder is refused after `kill -HUP` of the daemon.
#   deploy/make-keys.sh [DIR] [--gateway NAME]... [--subscriber NAME]... [--operator NAME]...
# Without names: gateway-1 and gateway-2, subscribers watch and dashboard,
# operator operator (compose's services).
set -eu
dir=deploy/keys
case "${1:-}" in --*|"") ;; *) dir=$1; shift ;; esac
keygen=${ISOSTREAM_KEYGEN:-isostream}
command -v "$keygen" > /dev/null 2>&1 || keygen=build/client/isostream

roles=""
while [ $# -gt 0 ]; do
  case "$1" in
    --gateway) roles="$roles gateways:$2"; shift 2 ;;
    --subscriber) roles="$roles subscribers:$2"; shift 2 ;;
    --operator) roles="$roles operators:$2"; shift 2 ;;
    *) echo "make-keys.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
[ -n "$roles" ] || roles="gateways:gateway-1 gateways:gateway-2 subscribers:watch subscribers:dashboard operators:operator"

mkdir -p "$dir/gateways" "$dir/subscribers" "$dir/operators"
make_pair() {
  [ -f "$dir/$1.key_secret" ] || "$keygen" keygen "$dir" "$1" > /dev/null
}
make_pair server
for entry in $roles; do
  folder=${entry%%:*}
  name=${entry#*:}
  make_pair "$name"
  cp "$dir/$name.key" "$dir/$folder/$name.key"
done
echo "keys in $dir: server and$(for e in $roles; do printf ' %s (%s)' "${e#*:}" "${e%%:*}"; done)"
