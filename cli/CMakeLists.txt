# cli/: the command lines. include/ holds the CLI11 option sets both
# programs share (input source, estimator flags, environment names); src/
# is the `isostream` program and its subcommands (extract, eval, gateway,
# watch, dashboard, control, keygen). isostreamd's main() is in server/.
find_package(CLI11 CONFIG REQUIRED)
add_library(isostream_cli INTERFACE)
target_include_directories(isostream_cli INTERFACE include)
target_link_libraries(isostream_cli INTERFACE isostream_io CLI11::CLI11)

add_executable(isostream
  src/main.cpp
  src/cmd_dashboard.cpp
  src/cmd_extract.cpp
  src/cmd_gateway.cpp
  src/cmd_watch.cpp
  src/cmd_control.cpp
  src/cmd_keygen.cpp
  src/cmd_eval.cpp
  src/cmd_cluster.cpp
)
target_link_libraries(isostream PRIVATE isostream_gateway_sources isostream_subscriber isostream_dashboard isostream_eval isostream_cluster isostream_cli)
# build/client/isostream is the path README, the scripts and operators' own
# tooling call; it stays where it always was.
set_target_properties(isostream PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/client)
# CLI11 is header-only and most of every subcommand's compile time: parse it
# once for all of them (a fresh CI build compiles this target three times).
target_precompile_headers(isostream PRIVATE <CLI/CLI.hpp>)
