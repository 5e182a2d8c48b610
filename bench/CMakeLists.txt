# bench/: isostream-bench, Google Benchmark microbenchmarks plus end-to-end
# and memory measurements, with VTK's vtkFlyingEdges3D as the same-run
# baseline when VTK is installed (deploy/install-deps.sh --bench).
find_package(benchmark QUIET)
if(NOT benchmark_FOUND)
  message(STATUS "Google Benchmark not found: bench/ is skipped")
  return()
endif()
# VTK 9.1's headers are not valid C++20 (template-id constructors), so the
# baseline is its own C++17 library behind a header without VTK types.
add_library(isostream_vtk_baseline STATIC vtk_baseline.cpp)
set_target_properties(isostream_vtk_baseline PROPERTIES CXX_STANDARD 17)
target_link_libraries(isostream_vtk_baseline PUBLIC isostream_core)
add_executable(isostream-bench isostream_bench.cpp cluster_bench.cpp)
target_link_libraries(isostream-bench PRIVATE isostream_server isostream_gateway_sources isostream_subscriber isostream_cluster isostream_vtk_baseline benchmark::benchmark)
# The stages section times extract()'s slab phases from core's private sweep header.
target_include_directories(isostream-bench PRIVATE ${PROJECT_SOURCE_DIR}/core/src)
find_package(VTK 9 QUIET COMPONENTS CommonCore CommonDataModel FiltersCore)
if(VTK_FOUND)
  message(STATUS "VTK ${VTK_VERSION} found: isostream-bench measures vtkFlyingEdges3D in the same run")
  target_compile_definitions(isostream_vtk_baseline PRIVATE ISOSTREAM_HAVE_VTK=1)
  target_link_libraries(isostream_vtk_baseline PRIVATE ${VTK_LIBRARIES})
  vtk_module_autoinit(TARGETS isostream_vtk_baseline MODULES ${VTK_LIBRARIES})
else()
  message(STATUS "VTK not found: isostream-bench runs without the VTK baseline")
endif()

add_executable(isostream-stage-times stage_times.cpp)
target_link_libraries(isostream-stage-times PRIVATE isostream_core)
add_executable(isostream-normals-dump normals_dump.cpp)
target_link_libraries(isostream-normals-dump PRIVATE isostream_core)
# Whether the machine gives two independent cores, window by window
# (a 2-thread figure says something about our code only in windows where they are).
add_executable(isostream-machine-phases machine_phases.cpp)
target_link_libraries(isostream-machine-phases PRIVATE isostream_core Threads::Threads)
# One extraction with normals in a loop, for pinned A/B runs of two builds.
add_executable(isostream-extract-loop extract_loop.cpp)
target_link_libraries(isostream-extract-loop PRIVATE isostream_core isostream_io)
# Other rules for a lost sample's value beside the fill, and the present-taps
# oracle (docs/ALGORITHMS.md, "Missing samples").
add_executable(isostream-fill-rules fill_rules.cpp)
target_link_libraries(isostream-fill-rules PRIVATE isostream_eval isostream_io)
