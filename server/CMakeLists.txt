# server/: the isostreamd daemon. The library holds everything but main() so
# the integration tests drive the real event loop over real sockets.
find_package(spdlog REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LMDB REQUIRED IMPORTED_TARGET lmdb)
add_library(isostream_server
  src/live_surface.cpp
  src/grid_window.cpp
  src/brick_cache.cpp
  src/frame_decoder.cpp
  src/frame_sequencer.cpp
  src/publish_pacer.cpp
  src/metrics.cpp
  src/logging.cpp
  src/http.cpp
  src/daemon.cpp
  src/zmq_transport.cpp
  src/frame_intake.cpp
  src/frame_admission.cpp
  src/ack_ledger.cpp
  src/snapshot_service.cpp
  src/store_health.cpp
  src/state_store.cpp
  src/sample_blocks.cpp
  src/sample_histories.cpp
  src/key_ring.cpp
  src/zap_handler.cpp
)
target_include_directories(isostream_server PUBLIC include)
target_link_libraries(isostream_server PUBLIC isostream_proto isostream_http spdlog::spdlog Threads::Threads PRIVATE PkgConfig::LMDB ZLIB::ZLIB)
add_executable(isostreamd src/main.cpp)
target_link_libraries(isostreamd PRIVATE isostream_server isostream_cluster isostream_cli)
