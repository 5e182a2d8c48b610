# proto/: the wire schema, generated with Debian's protoc at build time, the
# codec between it and plain C++ types (messages.hpp), and the ZeroMQ
# framing. The only target that knows protobuf: the generated header is a
# private include, so nothing built on isostream_proto can reach it.
find_package(Protobuf REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(ZMQ REQUIRED IMPORTED_TARGET libzmq)
protobuf_generate_cpp(PROTO_SRCS PROTO_HDRS isostream.proto)
add_library(isostream_proto ${PROTO_SRCS} src/codec.cpp src/transport.cpp src/curve.cpp)
target_include_directories(isostream_proto PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                              $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
                                       PRIVATE ${CMAKE_CURRENT_BINARY_DIR})
set_target_properties(isostream_proto PROPERTIES EXPORT_NAME proto)
target_link_libraries(isostream_proto PUBLIC PkgConfig::ZMQ isostream_core PRIVATE protobuf::libprotobuf)
# Generated code is not ours to lint.
set_source_files_properties(${PROTO_SRCS} PROPERTIES COMPILE_OPTIONS "-Wno-pedantic;-Wno-unused-parameter")
# Tests that forge malformed messages field by field need the generated
# types; they, and only they, link this.
add_library(isostream_proto_schema INTERFACE)
target_include_directories(isostream_proto_schema INTERFACE ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(isostream_proto_schema INTERFACE isostream_proto protobuf::libprotobuf)
