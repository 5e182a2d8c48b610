# Cluster mode: three NATS nodes (one JetStream cluster, R3, TLS, users and
# permissions from nats-users.conf), three shard daemons and a standby, two
# gateways owning halves of the array, the browser dashboard and Prometheus.
#   docker-compose -f deploy/cluster/docker-compose.yml up --build
# then open http://127.0.0.1:8080/. deploy/container-test.sh runs this file
# under podman. A one-shot `secrets` service makes the CA, the nodes'
# certificate and the four users' passwords into the `secrets` volume
# (make-secrets.sh, kept across runs); every other service reads them there.
# Kill a shard (docker-compose kill -s KILL shard-1) and the standby takes it
# over within the lease time; `isostream cluster status` inside any isostream
# container shows it.

x-isostream: &isostream
  image: isostream:dev
  build:
    context: ../..
    dockerfile: deploy/Dockerfile
  init: true
  stop_grace_period: 20s
  restart: unless-stopped
  volumes:
    - secrets:/secrets:ro
  # The NATS nodes too, so that `stop` stops every isostream service before
  # the bus (gateways wait for their last acks, shards commit and release).
  depends_on:
    cluster-init:
      condition: service_completed_successfully
    nats-0:
      condition: service_started
    nats-1:
      condition: service_started
    nats-2:
      condition: service_started

x-nats: &nats
  image: isostream-nats:dev
  build:
    context: .
    dockerfile: Dockerfile.nats
  init: true
  restart: unless-stopped
  stop_grace_period: 20s
  stop_signal: SIGINT  # nats-server exits 0 on SIGINT (1 on SIGTERM)
  # Passwords from the secrets volume into the environment nats-users.conf reads.
  command: ["sh", "-c", "set -a; . /secrets/passwords.env; exec nats-server -c /etc/isostream/nats.conf"]
  healthcheck:
    disable: true
  depends_on:
    secrets:
      condition: service_completed_successfully

# The bus, as every isostream program is given it.
x-bus: &bus tls://nats-0:4222,tls://nats-1:4222,tls://nats-2:4222

services:
  secrets:
    image: isostream-nats:dev
    build:
      context: .
      dockerfile: Dockerfile.nats
    command: ["isostream-cluster-secrets", "/secrets"]
    restart: "no"
    volumes:
      - secrets:/secrets

  nats-0:
    <<: *nats
    environment: {NATS_NAME: nats-0}
    volumes: [secrets:/secrets:ro, nats-0:/data, ./nats.conf:/etc/isostream/nats.conf:ro, ./nats-users.conf:/etc/isostream/nats-users.conf:ro]
  nats-1:
    <<: *nats
    environment: {NATS_NAME: nats-1}
    volumes: [secrets:/secrets:ro, nats-1:/data, ./nats.conf:/etc/isostream/nats.conf:ro, ./nats-users.conf:/etc/isostream/nats-users.conf:ro]
  nats-2:
    <<: *nats
    environment: {NATS_NAME: nats-2}
    volumes: [secrets:/secrets:ro, nats-2:/data, ./nats.conf:/etc/isostream/nats.conf:ro, ./nats-users.conf:/etc/isostream/nats-users.conf:ro]

  # Stores the array's settings and shard map once; later runs leave them be.
  cluster-init:
    image: isostream:dev
    init: true
    restart: on-failure
    environment:
      BUS: *bus
    command: ["sh", "-c", ". /secrets/passwords.env; exec isostream cluster init --bus \"$$BUS\" --bus-ca /secrets/ca.pem --bus-user operator --bus-password \"$$ISO_OPERATOR_PASSWORD\" --shards 3 --field six-peaks --n 96 --iso 0 --brick 16 --if-absent"]
    volumes:
      - secrets:/secrets:ro
    depends_on: [nats-0, nats-1, nats-2]

  shard-0: &shard
    <<: *isostream
    hostname: shard-0
    environment: &shard-env
      BUS: *bus
      WHICH: "--shard 0"
      ISOSTREAM_ADVERTISE: shard-0
      ISOSTREAM_PUBLISH: tcp://*:5557
      ISOSTREAM_SNAPSHOT: tcp://*:5556
      ISOSTREAM_METRICS: 0.0.0.0:9100
      ISOSTREAM_STATE_DIR: /data/state
    command: ["sh", "-c", ". /secrets/passwords.env; exec isostreamd --bus \"$$BUS\" --bus-ca /secrets/ca.pem --bus-user shard --bus-password \"$$ISO_SHARD_PASSWORD\" $$WHICH"]
    volumes: [secrets:/secrets:ro, shard-0:/data/state]
    healthcheck:
      test: ["CMD", "isostreamd", "probe", "http://127.0.0.1:9100/readyz"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 30s
  shard-1:
    <<: *shard
    hostname: shard-1
    environment: {<<: *shard-env, WHICH: "--shard 1", ISOSTREAM_ADVERTISE: shard-1}
    volumes: [secrets:/secrets:ro, shard-1:/data/state]
  shard-2:
    <<: *shard
    hostname: shard-2
    environment: {<<: *shard-env, WHICH: "--shard 2", ISOSTREAM_ADVERTISE: shard-2}
    volumes: [secrets:/secrets:ro, shard-2:/data/state]
  # Waits; serves the first shard whose owner is lost (not ready until then).
  standby:
    <<: *shard
    hostname: standby
    environment: {<<: *shard-env, WHICH: "--standby", ISOSTREAM_ADVERTISE: standby}
    volumes: [secrets:/secrets:ro, standby:/data/state]
    healthcheck:
      disable: true

  gateway-1: &gateway
    <<: *isostream
    environment: &gateway-env
      BUS: *bus
      ISOSTREAM_GATEWAY_FIELD: six-peaks
      ISOSTREAM_GATEWAY_N: "96"
      ISOSTREAM_GATEWAY_EVOLVE: drift
      ISOSTREAM_GATEWAY_DROPOUT: "0.002"
      ISOSTREAM_GATEWAY_RATE: "100"
      ISOSTREAM_GATEWAY_PART: 1/2
      ISOSTREAM_GATEWAY_ID: gw1
    command: ["sh", "-c", ". /secrets/passwords.env; exec isostream gateway --bus \"$$BUS\" --bus-ca /secrets/ca.pem --bus-user gateway --bus-password \"$$ISO_GATEWAY_PASSWORD\""]
    healthcheck:
      disable: true
  gateway-2:
    <<: *gateway
    environment: {<<: *gateway-env, ISOSTREAM_GATEWAY_PART: 2/2, ISOSTREAM_GATEWAY_ID: gw2}

  dashboard:
    <<: *isostream
    environment:
      BUS: *bus
      ISOSTREAM_DASHBOARD_HTTP: 0.0.0.0:8080
      ISOSTREAM_DASHBOARD_QUIET: "true"
    command: ["sh", "-c", ". /secrets/passwords.env; exec isostream dashboard --bus \"$$BUS\" --bus-ca /secrets/ca.pem --bus-user subscriber --bus-password \"$$ISO_SUBSCRIBER_PASSWORD\""]
    ports:
      - "127.0.0.1:8080:8080"
    healthcheck:
      test: ["CMD", "isostreamd", "probe", "http://127.0.0.1:8080/healthz"]
      interval: 10s
      timeout: 3s
      retries: 3

  prometheus:
    image: docker.io/prom/prometheus:v2.53.3
    command: ["--config.file=/etc/prometheus/prometheus.yml"]
    volumes:
      - ./prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - ../alerts.yml:/etc/prometheus/alerts.yml:ro
    ports:
      - "127.0.0.1:9090:9090"

volumes:
  secrets:
  nats-0:
  nats-1:
  nats-2:
  shard-0:
  shard-1:
  shard-2:
  standby:
