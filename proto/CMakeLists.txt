# proto/: the wire schema, generated with Debian's protoc at build time, and
# the small helpers every socket user shares (topics, framing, brick codec).
find_package(Protobuf REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(ZMQ REQUIRED IMPORTED_TARGET libzmq)
protobuf_generate_cpp(PROTO_SRCS PROTO_HDRS isostream.proto)
add_library(isostream_wire ${PROTO_SRCS} wire.cpp)
target_include_directories(isostream_wire PUBLIC ${CMAKE_CURRENT_BINARY_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(isostream_wire PUBLIC protobuf::libprotobuf PkgConfig::ZMQ isostream_core)
# Generated code is not ours to lint.
set_source_files_properties(${PROTO_SRCS} PROPERTIES COMPILE_OPTIONS "-Wno-pedantic;-Wno-unused-parameter")
