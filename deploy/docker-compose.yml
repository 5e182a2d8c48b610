# isostreamd + gateways + a dashboard watcher, configured by the same
# deploy/isostream.env that deploy/run-local.sh uses. Endpoints that differ
# between containers and plain processes are overridden per service.
#   docker-compose -f deploy/docker-compose.yml up --build
version: "3.8"

x-isostream: &isostream
  image: isostream:dev
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  init: true
  stop_grace_period: 20s
  restart: unless-stopped
  env_file: isostream.env

services:
  isostreamd:
    <<: *isostream
    command: ["isostreamd"]
    ports:
      - "5556:5556"
      - "5557:5557"
      - "5558:5558"
      - "9100:9100"
    healthcheck:
      test: ["CMD", "isostreamd", "probe", "http://127.0.0.1:9100/readyz"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 20s

  gateway-1:
    <<: *isostream
    command: ["isostream", "gateway"]
    environment:
      ISOSTREAM_GATEWAY_CONNECT: tcp://isostreamd:5558
      ISOSTREAM_GATEWAY_ID: gateway-1
    depends_on:
      isostreamd:
        condition: service_healthy

  gateway-2:
    <<: *isostream
    command: ["isostream", "gateway"]
    environment:
      ISOSTREAM_GATEWAY_CONNECT: tcp://isostreamd:5558
      ISOSTREAM_GATEWAY_ID: gateway-2
      ISOSTREAM_GATEWAY_SEED: "2"
      ISOSTREAM_GATEWAY_RATE: "50"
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
    volumes:
      - surfaces:/data/out
    depends_on:
      isostreamd:
        condition: service_healthy

volumes:
  surfaces:
