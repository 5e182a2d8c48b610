# client/: the `isostream` CLI (extract, eval, gateway, watch) and the
# subscriber library used by every program that follows the mesh stream.
add_library(isostream_client
  lib/mesh_store.cpp
  lib/clone_client.cpp
  lib/gateway.cpp
  lib/recording.cpp
  lib/gateway_link.cpp
)
target_include_directories(isostream_client PUBLIC include)
target_link_libraries(isostream_client PUBLIC isostream_proto isostream_io)

# The browser dashboard's server side (Beast HTTP + WebSocket) and its
# page, compiled in from web/.
set(ISOSTREAM_WEB_FILES ${CMAKE_CURRENT_SOURCE_DIR}/web/index.html ${CMAKE_CURRENT_SOURCE_DIR}/web/dashboard.js)
string(REPLACE ";" "|" ISOSTREAM_WEB_FILE_ARG "${ISOSTREAM_WEB_FILES}")  # one argument through the shell
add_custom_command(
  OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cpp
  COMMAND ${CMAKE_COMMAND} "-DFILES=${ISOSTREAM_WEB_FILE_ARG}" -DOUT=${CMAKE_CURRENT_BINARY_DIR}/web_assets.cpp
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_assets.cmake
  DEPENDS ${ISOSTREAM_WEB_FILES} ${CMAKE_CURRENT_SOURCE_DIR}/embed_assets.cmake
  COMMENT "Embedding the dashboard page"
  VERBATIM)
add_library(isostream_dashboard
  src/dashboard/brick_wire.cpp
  src/dashboard/prom_text.cpp
  src/dashboard/web_server.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cpp
)
target_include_directories(isostream_dashboard PUBLIC src/dashboard src)
target_link_libraries(isostream_dashboard PUBLIC isostream_client Threads::Threads PRIVATE Boost::headers)

add_executable(isostream
  src/main.cpp
  src/cmd_dashboard.cpp
  src/cmd_extract.cpp
  src/cmd_gateway.cpp
  src/cmd_watch.cpp
  src/cmd_control.cpp
  src/cmd_keygen.cpp
  src/cmd_eval.cpp
)
target_link_libraries(isostream PRIVATE isostream_client isostream_dashboard isostream_eval isostream_cli)
# CLI11 is header-only and most of every subcommand's compile time: parse it
# once for all of them (a fresh CI build compiles this target three times).
target_precompile_headers(isostream PRIVATE <CLI/CLI.hpp>)
