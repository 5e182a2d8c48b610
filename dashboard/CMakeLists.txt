# dashboard/: the browser dashboard's server side (Beast HTTP + WebSocket)
# and its page, compiled in from web/.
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
  src/brick_wire.cpp
  src/prom_text.cpp
  src/caller_check.cpp
  src/web_server.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cpp
)
target_include_directories(isostream_dashboard PUBLIC include PRIVATE src)
target_link_libraries(isostream_dashboard PUBLIC isostream_subscriber PRIVATE isostream_http)
