# subscriber/: the Clone subscriber (snapshot, then deltas, resync) and the
# mesh store it fills; every program that follows the mesh stream uses it.
add_library(isostream_subscriber
  src/clone_client.cpp
  src/mesh_store.cpp
)
target_include_directories(isostream_subscriber PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                                    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
# Installed as isostream::client (the SDK's name for a subscriber).
set_target_properties(isostream_subscriber PROPERTIES EXPORT_NAME client)
target_link_libraries(isostream_subscriber PUBLIC isostream_proto)
