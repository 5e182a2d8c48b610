#!/bin/sh
# Makes what deploy/cluster/docker-compose.yml's NATS nodes and clients need,
# into DIR (kept across runs: existing files are left alone):
#   ca.pem, ca.key           a private CA for the cluster
#   server.pem, server.key   the nodes' certificate (nats-0..nats-2, localhost)
#   passwords.env            ISO_{OPERATOR,SHARD,GATEWAY,SUBSCRIBER}_PASSWORD,
#                            random, for deploy/cluster/nats-users.conf
#   make-secrets.sh DIR
set -eu
dir=${1:?usage: make-secrets.sh DIR}
mkdir -p "$dir"
cd "$dir"
umask 077
if [ ! -s ca.pem ]; then
  openssl req -x509 -newkey rsa:2048 -nodes -days 3650 -subj "/CN=isostream cluster CA" \
    -keyout ca.key -out ca.pem 2>/dev/null
fi
if [ ! -s server.pem ]; then
  openssl req -newkey rsa:2048 -nodes -subj "/CN=nats" -keyout server.key -out server.csr 2>/dev/null
  printf 'subjectAltName=DNS:nats-0,DNS:nats-1,DNS:nats-2,DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\n' > server.ext
  openssl x509 -req -in server.csr -CA ca.pem -CAkey ca.key -CAcreateserial -days 3650 -extfile server.ext \
    -out server.pem 2>/dev/null
  rm -f server.csr server.ext
fi
if [ ! -s passwords.env ]; then
  for role in OPERATOR SHARD GATEWAY SUBSCRIBER; do
    # A letter first: nats-server reads a variable that starts with a digit as a number.
    echo "ISO_${role}_PASSWORD=pw$(openssl rand -hex 16)"
  done > passwords.env
fi
# Readable by the services' user (uid 10001 in both images), no one else.
chmod 0644 ca.pem server.pem
chmod 0640 server.key passwords.env
echo "secrets in $dir: ca.pem server.pem server.key passwords.env"
