# core/: algorithms only: grid, Marching Cubes and its table, orientation
# estimators, sparse conversion and fault models, analytic fields. No I/O,
# no networking, no third-party library.
add_library(isostream_core
  src/grid.cpp
  src/mesh.cpp
  src/huge_pages.cpp
  src/mc_table.cpp
  src/marching_cubes.cpp
  src/extract_normals.cpp
  src/normals.cpp
  src/sparse.cpp
  src/kriging.cpp
  src/missing.cpp
  src/surface.cpp
  src/fields.cpp
)
target_include_directories(isostream_core PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                             $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
set_target_properties(isostream_core PROPERTIES EXPORT_NAME core)
target_link_libraries(isostream_core PUBLIC Threads::Threads)
