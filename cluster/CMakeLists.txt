# cluster/: how one grid is split over shard daemons (shard map, ghost layer,
# frame splitting) and one shard's surface in whole-grid terms. No transport.
add_library(isostream_cluster
  src/shard_map.cpp
  src/shard_surface.cpp
)
target_include_directories(isostream_cluster PUBLIC include)
target_link_libraries(isostream_cluster PUBLIC isostream_server)
