# isostreamd + gateways + a file watcher + the browser dashboard, and the
# monitoring stack (Prometheus, Grafana), configured by the same
# deploy/isostream.env that deploy/run-local.sh uses. Endpoints that differ
# between containers and plain processes are overridden per service.
#   docker-compose -f deploy/docker-compose.yml up --build
# then open http://127.0.0.1:8080/ (the live surface), http://127.0.0.1:9090/
# (Prometheus) and http://127.0.0.1:3000/ (Grafana, dashboard "isostream").
# Ports are published on 127.0.0.1 only; to reach the daemon from other
# machines, publish them on an address of your choice. deploy/container-test.sh
# runs this file under podman (docker-compose against podman's API socket).
#
# CURVE is on: the one-shot `keygen` service makes the daemon's and every
# client's key pair into the `keys` volume (deploy/make-keys.sh, kept across
# runs), with the public halves in its gateways/, subscribers/ and operators/
# allowlist folders; every other service mounts it read-only. To add a client,
# run `isostream-make-keys /data/keys --subscriber NAME` in the keygen image
# and `kill -HUP` the daemon (docker-compose kill -s HUP isostreamd).

x-isostream: &isostream
  image: isostream:dev
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  init: true
  stop_grace_period: 20s
  restart: unless-stopped
  env_file: isostream.env

x-keys: &keys
  - keys:/data/keys:ro

services:
  keygen:
    <<: *isostream
    command: ["isostream-make-keys", "/data/keys"]
    restart: "no"
    healthcheck:
      disable: true
    volumes:
      - keys:/data/keys

  isostreamd:
    <<: *isostream
    command: ["isostreamd"]
    environment:
      # Frames, gateways' frame_seq and settings survive restarts and crashes.
      ISOSTREAM_STATE_DIR: /data/state
      ISOSTREAM_FRAMES: tcp://*:5558
      ISOSTREAM_PUBLISH: tcp://*:5557
      ISOSTREAM_SNAPSHOT: tcp://*:5556
      ISOSTREAM_METRICS: 0.0.0.0:9100
      ISOSTREAM_CURVE_SECRET: /data/keys/server.key_secret
      ISOSTREAM_ALLOW_GATEWAYS: /data/keys/gateways
      ISOSTREAM_ALLOW_SUBSCRIBERS: /data/keys/subscribers
      ISOSTREAM_ALLOW_OPERATORS: /data/keys/operators
    volumes:
      - state:/data/state
      - keys:/data/keys:ro
    ports:
      - "127.0.0.1:5556:5556"
      - "127.0.0.1:5557:5557"
      - "127.0.0.1:5558:5558"
      - "127.0.0.1:9100:9100"
    healthcheck:
      test: ["CMD", "isostreamd", "probe", "http://127.0.0.1:9100/readyz"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 20s
    depends_on:
      keygen:
        condition: service_completed_successfully

  gateway-1:
    <<: *isostream
    command: ["isostream", "gateway"]
    environment:
      ISOSTREAM_GATEWAY_CONNECT: tcp://isostreamd:5558
      ISOSTREAM_GATEWAY_PUBLISH: tcp://isostreamd:5557
      ISOSTREAM_GATEWAY_SNAPSHOT: tcp://isostreamd:5556
      ISOSTREAM_GATEWAY_ID: gateway-1
      ISOSTREAM_GATEWAY_PART: 1/2          # the two gateways own disjoint halves of the array
      ISOSTREAM_GATEWAY_CURVE_SERVER: /data/keys/server.key
      ISOSTREAM_GATEWAY_CURVE_KEY: /data/keys/gateway-1.key_secret   # its name is its gateway id
    volumes: *keys
    healthcheck:
      disable: true
    depends_on:
      isostreamd:
        condition: service_healthy

  gateway-2:
    <<: *isostream
    command: ["isostream", "gateway"]
    environment:
      ISOSTREAM_GATEWAY_CONNECT: tcp://isostreamd:5558
      ISOSTREAM_GATEWAY_PUBLISH: tcp://isostreamd:5557
      ISOSTREAM_GATEWAY_SNAPSHOT: tcp://isostreamd:5556
      ISOSTREAM_GATEWAY_ID: gateway-2
      ISOSTREAM_GATEWAY_SEED: "2"
      ISOSTREAM_GATEWAY_RATE: "50"
      ISOSTREAM_GATEWAY_PART: 2/2
      ISOSTREAM_GATEWAY_CURVE_SERVER: /data/keys/server.key
      ISOSTREAM_GATEWAY_CURVE_KEY: /data/keys/gateway-2.key_secret
    volumes: *keys
    healthcheck:
      disable: true
    depends_on:
      isostreamd:
        condition: service_healthy

  watch:
    <<: *isostream
    command: ["isostream", "watch"]
    environment:
      ISOSTREAM_WATCH_PUBLISH: tcp://isostreamd:5557
      ISOSTREAM_WATCH_SNAPSHOT: tcp://isostreamd:5556
      ISOSTREAM_WATCH_OUT: /data/out
      ISOSTREAM_WATCH_CURVE_SERVER: /data/keys/server.key
      ISOSTREAM_WATCH_CURVE_KEY: /data/keys/watch.key_secret
    healthcheck:
      disable: true
    volumes:
      - surfaces:/data/out
      - keys:/data/keys:ro
    depends_on:
      isostreamd:
        condition: service_healthy

  dashboard:
    <<: *isostream
    command: ["isostream", "dashboard"]
    environment:
      ISOSTREAM_DASHBOARD_PUBLISH: tcp://isostreamd:5557
      ISOSTREAM_DASHBOARD_SNAPSHOT: tcp://isostreamd:5556
      ISOSTREAM_DASHBOARD_HTTP: 0.0.0.0:8080
      ISOSTREAM_DASHBOARD_DAEMON_METRICS: http://isostreamd:9100/metrics
      ISOSTREAM_DASHBOARD_QUIET: "true"
      ISOSTREAM_DASHBOARD_CURVE_SERVER: /data/keys/server.key
      ISOSTREAM_DASHBOARD_CURVE_KEY: /data/keys/dashboard.key_secret
      # Read-only: the page's isovalue slider and estimator choice need
      # --control (ISOSTREAM_DASHBOARD_CONTROL: "true") and an operator's key
      # (ISOSTREAM_DASHBOARD_CURVE_KEY: /data/keys/operator.key_secret);
      # anyone who reaches port 8080 could then change the surface for every
      # subscriber.
    volumes: *keys
    ports:
      - "127.0.0.1:8080:8080"
    healthcheck:
      test: ["CMD", "isostreamd", "probe", "http://127.0.0.1:8080/healthz"]
      interval: 10s
      timeout: 3s
      retries: 3
    depends_on:
      isostreamd:
        condition: service_healthy

  # The standard monitoring stack, from the projects' official images (the
  # only services not built from deploy/Dockerfile).
  prometheus:
    image: docker.io/prom/prometheus:v2.53.3
    restart: unless-stopped
    command: ["--config.file=/etc/prometheus/prometheus.yml", "--storage.tsdb.path=/prometheus"]
    volumes:
      - ./prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - ./alerts.yml:/etc/prometheus/alerts.yml:ro
      - metrics:/prometheus
    ports:
      - "127.0.0.1:9090:9090"
    depends_on:
      - isostreamd

  grafana:
    image: docker.io/grafana/grafana-oss:11.4.0
    restart: unless-stopped
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
      GF_DASHBOARDS_DEFAULT_HOME_DASHBOARD_PATH: /var/lib/grafana/dashboards/isostream.json
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ./grafana/isostream.json:/var/lib/grafana/dashboards/isostream.json:ro
    ports:
      - "127.0.0.1:3000:3000"
    depends_on:
      - prometheus

volumes:
  surfaces:
  state:
  metrics:
  keys:
