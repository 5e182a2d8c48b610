# What `cmake --install` puts where, in three components (the Debian
# packages of cmake/Packaging.cmake are made of them):
#   daemon  isostreamd, its systemd unit and its configuration file
#   cli     the isostream program
#   dev     the SDK: isostream::gateway (frames out with acknowledgements,
#           resend and CURVE) and isostream::client (the Clone subscriber and
#           its mesh store), their static libraries and headers, and the CMake
#           package that find_package(isostream CONFIG) reads.
# The SDK targets pull in only what they need: core (plain types and
# algorithms) and proto (the wire, on libzmq; protobuf stays inside).
include(CMakePackageConfigHelpers)

install(TARGETS isostreamd RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT daemon)
install(FILES deploy/debian/isostreamd.service DESTINATION lib/systemd/system COMPONENT daemon)
install(FILES deploy/debian/isostreamd.toml DESTINATION /etc/isostream COMPONENT daemon)
install(TARGETS isostream RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT cli)

install(TARGETS isostream_core isostream_proto isostream_gateway isostream_subscriber
        EXPORT isostreamTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT dev)
# The SDK's headers and what they include, nothing else (the algorithms'
# internals stay in the tree).
install(FILES core/include/isostream/bitmask.hpp core/include/isostream/grid.hpp core/include/isostream/kriging.hpp
              core/include/isostream/mesh.hpp core/include/isostream/missing.hpp core/include/isostream/normals.hpp
              core/include/isostream/vec.hpp
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/isostream COMPONENT dev)
install(FILES proto/include/isostream/proto/codec.hpp proto/include/isostream/proto/curve.hpp
              proto/include/isostream/proto/errors.hpp proto/include/isostream/proto/messages.hpp
              proto/include/isostream/proto/transport.hpp
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/isostream/proto COMPONENT dev)
install(FILES gateway/include/isostream/gateway/gateway_link.hpp
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/isostream/gateway COMPONENT dev)
install(FILES subscriber/include/isostream/subscriber/clone_client.hpp
              subscriber/include/isostream/subscriber/mesh_store.hpp
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/isostream/subscriber COMPONENT dev)
set(ISOSTREAM_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/isostream)
install(EXPORT isostreamTargets NAMESPACE isostream:: DESTINATION ${ISOSTREAM_CMAKE_DIR} COMPONENT dev)
configure_package_config_file(cmake/isostreamConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/isostreamConfig.cmake
                              INSTALL_DESTINATION ${ISOSTREAM_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/isostreamConfigVersion.cmake
                                 COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/isostreamConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/isostreamConfigVersion.cmake
        DESTINATION ${ISOSTREAM_CMAKE_DIR} COMPONENT dev)
