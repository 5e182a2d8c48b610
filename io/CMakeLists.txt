# io/: files in and out: volume readers (NRRD, NIfTI, raw, gzip), mesh
# writers (PLY, GLB) and the software renderer with its PNG writer.
find_package(TinyGLTF REQUIRED)
add_library(isostream_io
  src/volume_io.cpp
  src/mesh_io.cpp
  src/render.cpp
)
target_include_directories(isostream_io PUBLIC include)
target_link_libraries(isostream_io PUBLIC isostream_core PRIVATE ZLIB::ZLIB PNG::PNG TinyGLTF::TinyGLTF)
