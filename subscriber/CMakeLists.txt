# subscriber/: the Clone subscriber (snapshot, then deltas, resync) and the
# mesh store it fills; every program that follows the mesh stream uses it.
add_library(isostream_subscriber
  src/clone_client.cpp
  src/mesh_store.cpp
)
target_include_directories(isostream_subscriber PUBLIC include)
target_link_libraries(isostream_subscriber PUBLIC isostream_proto)
