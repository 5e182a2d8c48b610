// mesh_io.hpp: standard mesh files. Binary little-endian PLY (float x y z
// nx ny nz, uchar/int face lists) and glTF 2.0 binary (.glb, via tinygltf).
// Normals are written unit length and flipped to the gradient direction
// convention of the caller; an undefined (zero) normal is written as zero.
#pragma once
#include <string>

#include "isostream/mesh.hpp"

namespace isostream {

void write_ply(const Mesh& mesh, const std::string& path);
Mesh read_ply(const std::string& path);  // reads what write_ply writes (for tests and tools)
void write_glb(const Mesh& mesh, const std::string& path);

}  // namespace isostream
