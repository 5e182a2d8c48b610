# cli/: the CLI11 option sets every program shares (input source, estimator
# flags, environment names), header-only.
find_package(CLI11 CONFIG REQUIRED)
add_library(isostream_cli INTERFACE)
target_include_directories(isostream_cli INTERFACE include)
target_link_libraries(isostream_cli INTERFACE isostream_io CLI11::CLI11)
