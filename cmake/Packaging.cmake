# cpack -G DEB: three Debian packages from the components of Install.cmake.
#   isostreamd     the daemon, run by systemd as user isostream
#                  (deploy/debian/: the unit, its configuration, maintainer scripts)
#   isostream      the isostream program (gateway, watch, dashboard, extract, ...)
#   isostream-dev  the C++ SDK (find_package(isostream CONFIG))
# Shared-library dependencies come from dpkg-shlibdeps; the rest is listed.
# deploy/package-test.sh builds them and installs them into a fresh container.
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME isostream)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_CONTACT "isostream maintainers <maintainers@isostream.invalid>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "live isosurfaces from sensor arrays with dropouts")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_DEB_COMPONENT_INSTALL ON)
set(CPACK_COMPONENTS_ALL daemon cli dev)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_DEBIAN_PACKAGE_HOMEPAGE "https://github.com/isostream/isostream")

set(CPACK_DEBIAN_DAEMON_PACKAGE_NAME isostreamd)
set(CPACK_COMPONENT_DAEMON_DESCRIPTION
    "isostream daemon: live isosurfaces from sensor arrays\n Keeps a sensor array's grid, estimates missing samples, re-extracts only\n the bricks frames changed and publishes mesh deltas over ZeroMQ, with\n acknowledged, durable ingest (LMDB), CURVE and Prometheus metrics.\n Runs as the isostreamd systemd service.")
set(CPACK_DEBIAN_DAEMON_PACKAGE_DEPENDS "adduser")
set(CPACK_DEBIAN_DAEMON_PACKAGE_CONTROL_EXTRA
    ${PROJECT_SOURCE_DIR}/deploy/debian/postinst ${PROJECT_SOURCE_DIR}/deploy/debian/prerm
    ${PROJECT_SOURCE_DIR}/deploy/debian/postrm ${PROJECT_SOURCE_DIR}/deploy/debian/conffiles)
set(CPACK_DEBIAN_DAEMON_PACKAGE_CONTROL_STRICT_PERMISSION ON)

set(CPACK_DEBIAN_CLI_PACKAGE_NAME isostream)
set(CPACK_COMPONENT_CLI_DESCRIPTION
    "isostream command line: gateways, watchers, dashboard, offline extraction\n Sends sensor frames to isostreamd, follows and saves its surface, serves a\n browser dashboard, extracts isosurfaces from volume files, and sets up\n cluster mode on NATS JetStream.")
set(CPACK_DEBIAN_CLI_PACKAGE_DEPENDS "libjs-three")

set(CPACK_DEBIAN_DEV_PACKAGE_NAME isostream-dev)
set(CPACK_COMPONENT_DEV_DESCRIPTION
    "isostream C++ SDK: gateway and subscriber libraries\n find_package(isostream CONFIG) gives isostream::gateway (frames to\n isostreamd, acknowledged and resent, CURVE) and isostream::client (the\n live surface: snapshot, deltas, resync). Static libraries and headers.")
set(CPACK_DEBIAN_DEV_PACKAGE_DEPENDS "libzmq3-dev, cppzmq-dev, libprotobuf-dev, pkg-config, cmake (>= 3.25)")
set(CPACK_DEBIAN_DEV_PACKAGE_SECTION libdevel)
include(CPack)
