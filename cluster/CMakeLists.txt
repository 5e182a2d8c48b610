# cluster/: one grid split over shard daemons. The pure part (shard map,
# ghost layer, frame pieces, a shard's surface in whole-grid terms) and the
# cluster's records on the bus (config, leases, the shard transport).
find_package(nlohmann_json REQUIRED)
add_library(isostream_cluster
  src/shard_map.cpp
  src/shard_surface.cpp
  src/cluster_config.cpp
  src/lease.cpp
  src/piece_wire.cpp
  src/shard_transport.cpp
  src/shard_daemon.cpp
  src/cluster_client.cpp
  src/bus_gateway.cpp
  src/shard_follower.cpp
)
target_include_directories(isostream_cluster PUBLIC include)
target_link_libraries(isostream_cluster PUBLIC isostream_server isostream_bus isostream_subscriber PRIVATE nlohmann_json::nlohmann_json)
