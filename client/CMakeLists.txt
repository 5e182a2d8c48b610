# client/: the `isostream` CLI (extract, eval, gateway, watch) and the
# subscriber library used by every program that follows the mesh stream.
add_library(isostream_client
  lib/mesh_store.cpp
  lib/clone_client.cpp
  lib/gateway.cpp
  lib/recording.cpp
)
target_include_directories(isostream_client PUBLIC include)
target_link_libraries(isostream_client PUBLIC isostream_proto isostream_io)

add_executable(isostream
  src/main.cpp
  src/cmd_extract.cpp
  src/cmd_gateway.cpp
  src/cmd_watch.cpp
  src/cmd_control.cpp
  src/cmd_eval.cpp
)
target_link_libraries(isostream PRIVATE isostream_client isostream_eval isostream_cli)
