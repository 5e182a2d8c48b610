# isostream: build stage uses the same install script as a developer
# machine and CI, so the two never drift; the runtime stage carries only the
# shared libraries the binaries link against, and runs as a non-root user.
#   docker build -f deploy/Dockerfile -t isostream:dev .
FROM debian:bookworm-slim AS build
COPY deploy/install-deps.sh /src/deploy/install-deps.sh
RUN /src/deploy/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . /src
RUN cmake -S /src -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release \
      -DISOSTREAM_BUILD_TESTS=OFF -DISOSTREAM_BUILD_BENCH=OFF \
 && cmake --build /build --target isostreamd isostream

FROM debian:bookworm-slim AS runtime
COPY deploy/install-deps.sh /tmp/install-deps.sh
RUN /tmp/install-deps.sh --runtime && rm -rf /var/lib/apt/lists/* /tmp/install-deps.sh \
 && useradd --system --uid 10001 --home-dir /data --create-home isostream
COPY --from=build /build/server/isostreamd /build/client/isostream /usr/local/bin/
USER isostream
WORKDIR /data
EXPOSE 5556 5557 5558 9100
ENTRYPOINT []
CMD ["isostreamd", "--help"]
