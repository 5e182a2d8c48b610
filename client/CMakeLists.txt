# client/: the `isostream` CLI (extract, eval, gateway, watch) and the
# subscriber library used by every program that follows the mesh stream.
add_executable(isostream
  src/main.cpp
  src/cmd_extract.cpp
)
target_link_libraries(isostream PRIVATE isostream_core)
