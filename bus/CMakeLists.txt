# bus/: the cluster's message bus, NATS JetStream through Debian's libnats
# (streams, pull consumers, key-value buckets). Only this folder includes nats.h.
# pkg-config, not find_package(cnats): bookworm's cnats-config.cmake names a
# static library the package does not ship, which fails configuration.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBNATS REQUIRED IMPORTED_TARGET libnats)
add_library(isostream_bus
  src/bus.cpp
  src/kv.cpp
  src/publisher.cpp
)
target_include_directories(isostream_bus PUBLIC include)
target_link_libraries(isostream_bus PRIVATE PkgConfig::LIBNATS)
