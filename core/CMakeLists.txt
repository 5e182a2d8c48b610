# core/: grid, Marching Cubes, orientation estimators, fields, volume and mesh
# I/O, software renderer. No networking.
find_package(TinyGLTF REQUIRED)
add_library(isostream_core
  src/grid.cpp
  src/mesh.cpp
  src/mc_table.cpp
  src/marching_cubes.cpp
  src/normals.cpp
  src/sparse.cpp
  src/fields.cpp
  src/volume_io.cpp
  src/mesh_io.cpp
  src/render.cpp
)
target_include_directories(isostream_core PUBLIC include)
target_link_libraries(isostream_core PUBLIC Threads::Threads PRIVATE ZLIB::ZLIB PNG::PNG TinyGLTF::TinyGLTF)
