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

set(ISOSTREAM_TEST_LIBS isostream_server isostream_client isostream_proto_schema)
isostream_test(test_mesh_store test_mesh_store.cpp)
isostream_test(test_daemon test_daemon.cpp)
add_dependencies(test_daemon isostreamd)
isostream_test(test_end_to_end test_end_to_end.cpp)
add_dependencies(test_end_to_end isostreamd isostream)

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
                   ${PROJECT_SOURCE_DIR}/deploy/demo.sh ${PROJECT_SOURCE_DIR}/deploy/run-local.sh
                   ${PROJECT_SOURCE_DIR}/.ci/run ${CMAKE_CURRENT_SOURCE_DIR}/run_local_smoke.sh ${PROJECT_SOURCE_DIR}/bench/run.sh
           WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
endif()

set(ISOSTREAM_TEST_LIBS isostream_eval)
isostream_test(test_eval test_eval.cpp)
