# isostream: the build stage uses the same install script as a developer
# machine and CI (its --image mode: no test, lint or bench tools), so the two
# never drift; the runtime stage carries only the shared libraries the
# binaries link against, and runs as a non-root user (uid = gid = 10001).
#   docker build -f deploy/Dockerfile -t isostream:dev .
# deploy/container-test.sh builds it with podman and runs the compose file.
FROM debian:bookworm-slim AS build
COPY deploy/install-deps.sh /src/deploy/install-deps.sh
RUN /src/deploy/install-deps.sh --image && apt-get clean && rm -rf /var/lib/apt/lists/*
COPY . /src
RUN cmake -S /src -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DISOSTREAM_BUILD_TESTS=OFF -DISOSTREAM_BUILD_BENCH=OFF \
 && cmake --build /build --target isostreamd isostream

FROM debian:bookworm-slim AS runtime
COPY deploy/install-deps.sh /tmp/install-deps.sh
# Clean apt's lists and caches here: a base image without Docker's apt
# configuration (an mmdebstrap one, say) keeps them otherwise.
RUN /tmp/install-deps.sh --runtime \
 && apt-get clean && rm -rf /var/lib/apt/lists/* /var/cache/apt/*.bin /var/cache/apt/archives/*.deb /tmp/install-deps.sh \
 && groupadd --system --gid 10001 isostream \
 && useradd --system --uid 10001 --gid 10001 --home-dir /data --create-home isostream \
 && mkdir -p /data/out /data/state /data/keys && chown isostream:isostream /data/out /data/state /data/keys
COPY --from=build /build/server/isostreamd /build/client/isostream /usr/local/bin/
COPY deploy/make-keys.sh /usr/local/bin/isostream-make-keys
USER isostream
WORKDIR /data
# Named volumes mounted at these paths start as copies of them, owned by the
# user above; a volume at a path the image lacks would be root's, and the
# daemon or the watcher could not write.
VOLUME ["/data/state", "/data/out", "/data/keys"]
EXPOSE 5556 5557 5558 9100
# For the daemon; compose turns it off for gateways and watchers.
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
  CMD ["isostreamd", "probe", "http://127.0.0.1:9100/readyz", "--timeout-ms", "2000"]
ENTRYPOINT []
CMD ["isostreamd", "--help"]
