find_package(GTest REQUIRED)
include(GoogleTest)

# One executable per area so ctest can run them in parallel.
function(isostream_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE GTest::gtest_main ${ISOSTREAM_TEST_LIBS})
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(${name} PRIVATE ISOSTREAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                                             ISOSTREAM_BINARY_DIR="${PROJECT_BINARY_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
endfunction()

set(ISOSTREAM_TEST_LIBS isostream_core)
isostream_test(test_mc_table test_mc_table.cpp)
isostream_test(test_normals test_normals.cpp)
isostream_test(test_missing test_missing.cpp)

set(ISOSTREAM_TEST_LIBS isostream_io)
isostream_test(test_extract test_extract.cpp)
isostream_test(test_render test_render.cpp)
isostream_test(test_volume_io test_volume_io.cpp)
isostream_test(test_mesh_io test_mesh_io.cpp)
find_package(TinyGLTF REQUIRED)
target_link_libraries(test_mesh_io PRIVATE TinyGLTF::TinyGLTF)
target_link_libraries(test_volume_io PRIVATE ZLIB::ZLIB)

set(ISOSTREAM_TEST_LIBS isostream_proto_schema)
isostream_test(test_codec test_codec.cpp)

set(ISOSTREAM_TEST_LIBS isostream_server)
isostream_test(test_live_surface test_live_surface.cpp)
isostream_test(test_frame_path test_frame_path.cpp)
target_link_libraries(test_frame_path PRIVATE isostream_proto_schema)  # forges frames our encoder never sends
isostream_test(test_http test_http.cpp)
isostream_test(test_state_store test_state_store.cpp)
find_package(PkgConfig REQUIRED)
pkg_check_modules(TEST_LMDB REQUIRED IMPORTED_TARGET lmdb)  # writes a format 1 store by hand
target_link_libraries(test_state_store PRIVATE PkgConfig::TEST_LMDB)
isostream_test(test_daemon_units test_daemon_units.cpp)

set(ISOSTREAM_TEST_LIBS isostream_cluster)
isostream_test(test_cluster_map test_cluster_map.cpp)

# Real nats-server processes (tests/support/nats_server.hpp); skipped when
# Debian's nats-server is not installed.
set(ISOSTREAM_TEST_LIBS isostream_bus isostream_http)
isostream_test(test_bus test_bus.cpp)
set(ISOSTREAM_TEST_LIBS isostream_server isostream_gateway_sources isostream_subscriber isostream_io isostream_bus)
isostream_test(test_cluster test_cluster.cpp)
add_dependencies(test_cluster isostreamd isostream)

set(ISOSTREAM_TEST_LIBS isostream_server isostream_gateway_sources isostream_subscriber isostream_proto_schema)
isostream_test(test_mesh_store test_mesh_store.cpp)
isostream_test(test_daemon test_daemon.cpp)
add_dependencies(test_daemon isostreamd)
isostream_test(test_end_to_end test_end_to_end.cpp)
add_dependencies(test_end_to_end isostreamd isostream)
isostream_test(test_durability test_durability.cpp)
add_dependencies(test_durability isostreamd isostream)
isostream_test(test_security test_security.cpp)
add_dependencies(test_security isostreamd isostream)
# An independent CURVE client: Debian's python3 with pyzmq's zmq.auth and a
# protoc-compiled schema (exit 77 = python3-zmq or python3-protobuf missing).
add_test(NAME security.pyzmq_client
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/python/curve_client.py $<TARGET_FILE:isostreamd>
                 $<TARGET_FILE:isostream> ${PROJECT_SOURCE_DIR}/proto/isostream.proto
                 ${CMAKE_CURRENT_BINARY_DIR}/pyzmq_client_work)
set_tests_properties(security.pyzmq_client PROPERTIES TIMEOUT 120 SKIP_RETURN_CODE 77)
# An independent Clone subscriber written from docs/PROTOCOL.md alone (pyzmq +
# protoc, tests/python/wire_peers.py): two of them follow a live daemon and gateway and must end with the
# offline extraction of the final grid, flags included.
add_test(NAME protocol.independent_clone_client
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/python/clone_client.py $<TARGET_FILE:isostreamd>
                 $<TARGET_FILE:isostream> ${PROJECT_SOURCE_DIR}/proto/isostream.proto
                 ${CMAKE_CURRENT_BINARY_DIR}/clone_client_work)
set_tests_properties(protocol.independent_clone_client PROPERTIES TIMEOUT 180 SKIP_RETURN_CODE 77)
# An independent gateway from the same document: every sample encoding, acks,
# a resent old frame, and the daemon's surface equal to the offline extract of what it sent.
add_test(NAME protocol.independent_gateway
         COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/python/gateway_client.py $<TARGET_FILE:isostreamd>
                 $<TARGET_FILE:isostream> ${PROJECT_SOURCE_DIR}/proto/isostream.proto
                 ${CMAKE_CURRENT_BINARY_DIR}/gateway_client_work)
set_tests_properties(protocol.independent_gateway PROPERTIES TIMEOUT 180 SKIP_RETURN_CODE 77)
# The Python package (python/), installed as a user installs it: `pip install` of a copy of python/
# into a venv that sees Debian's python3-zmq, python3-protobuf and python3-numpy, offline. Then its
# tests against real daemons (tests/python_sdk/test_sdk.py) and the plotting example of docs/PYTHON.md.
set(ISOSTREAM_PY_WORK ${CMAKE_CURRENT_BINARY_DIR}/python_sdk)
add_test(NAME python.sdk_install
         COMMAND sh -c "rm -rf '${ISOSTREAM_PY_WORK}' && mkdir -p '${ISOSTREAM_PY_WORK}' && cp -r '${PROJECT_SOURCE_DIR}/python' '${ISOSTREAM_PY_WORK}/src' && rm -rf '${ISOSTREAM_PY_WORK}/src/build' '${ISOSTREAM_PY_WORK}/src/isostream.egg-info' && /usr/bin/python3 -m venv --system-site-packages '${ISOSTREAM_PY_WORK}/venv' && '${ISOSTREAM_PY_WORK}/venv/bin/pip' install --no-index --quiet --disable-pip-version-check '${ISOSTREAM_PY_WORK}/src'")
set_tests_properties(python.sdk_install PROPERTIES TIMEOUT 120 FIXTURES_SETUP python_sdk)
add_test(NAME python.sdk
         COMMAND ${ISOSTREAM_PY_WORK}/venv/bin/python ${CMAKE_CURRENT_SOURCE_DIR}/python_sdk/test_sdk.py
                 $<TARGET_FILE:isostreamd> $<TARGET_FILE:isostream> ${ISOSTREAM_PY_WORK}/work)
set_tests_properties(python.sdk PROPERTIES TIMEOUT 300 FIXTURES_REQUIRED python_sdk)
add_test(NAME python.plot_example
         COMMAND ${ISOSTREAM_PY_WORK}/venv/bin/python ${CMAKE_CURRENT_SOURCE_DIR}/python_sdk/run_example.py
                 $<TARGET_FILE:isostreamd> ${PROJECT_SOURCE_DIR}/examples/python/plot_surface.py ${ISOSTREAM_PY_WORK}/example
                 ${PROJECT_SOURCE_DIR}/docs/PYTHON.md)
set_tests_properties(python.plot_example PROPERTIES TIMEOUT 120 FIXTURES_REQUIRED python_sdk)
# The package's isostream_pb2.py is protoc's output for proto/isostream.proto, byte for byte.
add_test(NAME python.sdk_schema_current
         COMMAND sh -c "d=$(mktemp -d) && protoc --proto_path='${PROJECT_SOURCE_DIR}/proto' --python_out=\"$d\" isostream.proto && cmp \"$d/isostream_pb2.py\" '${PROJECT_SOURCE_DIR}/python/isostream/isostream_pb2.py'; r=$?; rm -rf \"$d\"; exit $r")

# The C++ SDK from outside the tree: installed (dev component), examples/cpp built against the
# installed package only, and run against a daemon.
# Not in sanitizer builds: their static libraries need the sanitizer runtime a user's build lacks.
if(NOT CMAKE_BUILD_TYPE MATCHES "^(asan|fuzz)$")
  add_test(NAME sdk.cpp_examples_against_installed_sdk
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/sdk_test.sh ${PROJECT_BINARY_DIR} ${PROJECT_SOURCE_DIR}
                   ${CMAKE_CURRENT_BINARY_DIR}/sdk_work)
  set_tests_properties(sdk.cpp_examples_against_installed_sdk PROPERTIES TIMEOUT 300)
endif()

# The soak runs alone: it measures the daemon's health latency under load.
add_executable(test_soak test_soak.cpp)
target_link_libraries(test_soak PRIVATE GTest::gtest_main ${ISOSTREAM_TEST_LIBS})
target_include_directories(test_soak PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(test_soak PRIVATE ISOSTREAM_BINARY_DIR="${PROJECT_BINARY_DIR}")
add_dependencies(test_soak isostreamd isostream)
add_test(NAME soak.everything_hostile_at_once COMMAND test_soak --gtest_filter=-*Flood*)
set_tests_properties(soak.everything_hostile_at_once PROPERTIES TIMEOUT 120 RUN_SERIAL TRUE LABELS soak)
add_test(NAME soak.ingest_flood_held_to_budget COMMAND test_soak --gtest_filter=*Flood*)
set_tests_properties(soak.ingest_flood_held_to_budget PROPERTIES TIMEOUT 120 RUN_SERIAL TRUE LABELS soak)

# The browser dashboard: its server without a browser, then the whole thing
# in Debian's chromium (playwright-core from tests/browser/node_modules; exit
# 77 = not installed, reported as skipped).
set(ISOSTREAM_TEST_LIBS isostream_dashboard)
isostream_test(test_dashboard test_dashboard.cpp)
target_link_libraries(test_dashboard PRIVATE Boost::headers isostream_http)
find_program(NODE node)
if(NODE)
  add_test(NAME browser.dashboard
           COMMAND ${NODE} ${CMAKE_CURRENT_SOURCE_DIR}/browser/dashboard.test.mjs ${PROJECT_BINARY_DIR}
                   ${PROJECT_BINARY_DIR}/dashboard.png)
  set_tests_properties(browser.dashboard PROPERTIES TIMEOUT 240 RUN_SERIAL TRUE SKIP_RETURN_CODE 77 LABELS browser)
endif()

# The monitoring stack: promtool and a real prometheus against a real daemon.
add_test(NAME deploy.monitoring COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/monitoring_test.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(deploy.monitoring PROPERTIES TIMEOUT 120 SKIP_RETURN_CODE 77)

# deploy/: the local topology runs; the compose file and shell scripts lint.
add_test(NAME deploy.run_local_smoke
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_local_smoke.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
set_tests_properties(deploy.run_local_smoke PROPERTIES TIMEOUT 120 RUN_SERIAL TRUE)
find_program(DOCKER_COMPOSE docker-compose)
if(DOCKER_COMPOSE)
  add_test(NAME deploy.compose_config
           COMMAND ${DOCKER_COMPOSE} -f ${PROJECT_SOURCE_DIR}/deploy/docker-compose.yml config -q)
endif()
find_program(SHELLCHECK shellcheck)
if(SHELLCHECK)
  add_test(NAME deploy.shellcheck
           COMMAND ${SHELLCHECK} -x ${PROJECT_SOURCE_DIR}/deploy/install-deps.sh ${PROJECT_SOURCE_DIR}/deploy/test.sh
                   ${PROJECT_SOURCE_DIR}/deploy/demo.sh ${PROJECT_SOURCE_DIR}/deploy/run-local.sh ${PROJECT_SOURCE_DIR}/deploy/container-test.sh
                   ${PROJECT_SOURCE_DIR}/deploy/package-test.sh ${CMAKE_CURRENT_SOURCE_DIR}/sdk_test.sh
                   ${PROJECT_SOURCE_DIR}/.ci/run ${CMAKE_CURRENT_SOURCE_DIR}/run_local_smoke.sh ${PROJECT_SOURCE_DIR}/bench/run.sh
                   ${CMAKE_CURRENT_SOURCE_DIR}/monitoring_test.sh ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/run.sh
           WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
endif()

set(ISOSTREAM_TEST_LIBS isostream_eval)
isostream_test(test_eval test_eval.cpp)
