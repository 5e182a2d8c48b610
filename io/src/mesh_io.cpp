// mesh_io.cpp: PLY by hand (the format is a header and two arrays), glTF by
// tinygltf so the container, buffer views and accessors are done right.
#include "isostream/io/mesh_io.hpp"

#include <tiny_gltf.h>

#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace isostream {

namespace {
Vec3f unit(Vec3f n) { return to_f(normalized(to_d(n))); }
}  // namespace

void write_ply(const Mesh& m, const std::string& path) {
  std::ofstream out(path, std::ios::binary);
  if (!out) throw std::runtime_error(path + ": cannot open for writing");
  out << "ply\nformat binary_little_endian 1.0\ncomment isostream\nelement vertex "
      << m.vertex_count()
      << "\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\n"
         "property float ny\nproperty float nz\nelement face "
      << m.triangle_count() << "\nproperty list uchar int vertex_indices\nend_header\n";
  const bool with_n = m.normals.size() == m.vertex_count();
  for (std::size_t i = 0; i < m.vertex_count(); ++i) {
    const Vec3f n = with_n ? unit(m.normals[i]) : Vec3f{};
    const float v[6] = {m.positions[i].x, m.positions[i].y, m.positions[i].z, n.x, n.y, n.z};
    out.write(reinterpret_cast<const char*>(v), sizeof v);
  }
  for (std::size_t t = 0; t < m.triangle_count(); ++t) {
    char rec[13];
    rec[0] = 3;
    for (int k = 0; k < 3; ++k) {
      const std::int32_t idx = std::int32_t(m.triangles[3 * t + k]);
      std::memcpy(rec + 1 + 4 * k, &idx, 4);
    }
    out.write(rec, sizeof rec);
  }
  if (!out) throw std::runtime_error(path + ": write failed");
}

Mesh read_ply(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open");
  std::string line;
  std::size_t nv = 0, nf = 0;
  int vprops = 0;
  bool binary_le = false;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    std::string w;
    ls >> w;
    if (w == "format") { std::string f; ls >> f; binary_le = f == "binary_little_endian"; }
    else if (w == "element") { std::string e; std::size_t n; ls >> e >> n; (e == "vertex" ? nv : nf) = n; }
    else if (w == "property") { std::string t; ls >> t; if (t != "list") ++vprops; }
    else if (w == "end_header") break;
  }
  if (!binary_le || vprops != 6) throw std::runtime_error(path + ": not an isostream PLY");
  Mesh m;
  for (std::size_t i = 0; i < nv; ++i) {
    float v[6];
    in.read(reinterpret_cast<char*>(v), sizeof v);
    m.positions.push_back({v[0], v[1], v[2]});
    m.normals.push_back({v[3], v[4], v[5]});
    m.keys.push_back(i);
  }
  for (std::size_t t = 0; t < nf; ++t) {
    char rec[13];
    in.read(rec, sizeof rec);
    if (rec[0] != 3) throw std::runtime_error(path + ": non-triangle face");
    for (int k = 0; k < 3; ++k) {
      std::int32_t idx;
      std::memcpy(&idx, rec + 1 + 4 * k, 4);
      m.triangles.push_back(std::uint32_t(idx));
    }
  }
  if (!in) throw std::runtime_error(path + ": truncated");
  return m;
}

void write_glb(const Mesh& m, const std::string& path) {
  tinygltf::Model model;
  tinygltf::Buffer buffer;
  const std::size_t nv = m.vertex_count();
  const std::size_t pos_bytes = nv * 12, idx_bytes = m.triangles.size() * 4;
  buffer.data.resize(2 * pos_bytes + idx_bytes);
  float lo[3] = {std::numeric_limits<float>::max(), std::numeric_limits<float>::max(), std::numeric_limits<float>::max()};
  float hi[3] = {-lo[0], -lo[1], -lo[2]};
  for (std::size_t i = 0; i < nv; ++i) {
    const float p[3] = {m.positions[i].x, m.positions[i].y, m.positions[i].z};
    // glTF requires unit normals; an undefined one gets +z so viewers accept it.
    Vec3f n = m.normals.size() == nv ? unit(m.normals[i]) : Vec3f{};
    if (n.x == 0 && n.y == 0 && n.z == 0) n = {0, 0, 1};
    const float q[3] = {n.x, n.y, n.z};
    std::memcpy(buffer.data.data() + 12 * i, p, 12);
    std::memcpy(buffer.data.data() + pos_bytes + 12 * i, q, 12);
    for (int a = 0; a < 3; ++a) { lo[a] = std::min(lo[a], p[a]); hi[a] = std::max(hi[a], p[a]); }
  }
  std::memcpy(buffer.data.data() + 2 * pos_bytes, m.triangles.data(), idx_bytes);
  model.buffers.push_back(std::move(buffer));

  auto view = [&](std::size_t offset, std::size_t length, int target) {
    tinygltf::BufferView v;
    v.buffer = 0;
    v.byteOffset = offset;
    v.byteLength = length;
    v.target = target;
    model.bufferViews.push_back(v);
    return int(model.bufferViews.size() - 1);
  };
  auto accessor = [&](int view_id, int comp, std::size_t count, int type) {
    tinygltf::Accessor a;
    a.bufferView = view_id;
    a.componentType = comp;
    a.count = count;
    a.type = type;
    model.accessors.push_back(a);
    return int(model.accessors.size() - 1);
  };
  const int pos = accessor(view(0, pos_bytes, TINYGLTF_TARGET_ARRAY_BUFFER),
                           TINYGLTF_COMPONENT_TYPE_FLOAT, nv, TINYGLTF_TYPE_VEC3);
  if (nv) {
    model.accessors[std::size_t(pos)].minValues = {lo[0], lo[1], lo[2]};
    model.accessors[std::size_t(pos)].maxValues = {hi[0], hi[1], hi[2]};
  }
  const int nrm = accessor(view(pos_bytes, pos_bytes, TINYGLTF_TARGET_ARRAY_BUFFER),
                           TINYGLTF_COMPONENT_TYPE_FLOAT, nv, TINYGLTF_TYPE_VEC3);
  const int idx = accessor(view(2 * pos_bytes, idx_bytes, TINYGLTF_TARGET_ELEMENT_ARRAY_BUFFER),
                           TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT, m.triangles.size(), TINYGLTF_TYPE_SCALAR);

  tinygltf::Primitive prim;
  prim.attributes["POSITION"] = pos;
  prim.attributes["NORMAL"] = nrm;
  prim.indices = idx;
  prim.mode = TINYGLTF_MODE_TRIANGLES;
  prim.material = 0;
  tinygltf::Material mat;
  mat.name = "isosurface";
  mat.pbrMetallicRoughness.baseColorFactor = {0.8, 0.75, 0.65, 1.0};
  mat.doubleSided = true;  // the gradient convention may face either way
  model.materials.push_back(mat);
  tinygltf::Mesh mesh;
  mesh.name = "isosurface";
  mesh.primitives.push_back(prim);
  model.meshes.push_back(mesh);
  tinygltf::Node node;
  node.mesh = 0;
  model.nodes.push_back(node);
  tinygltf::Scene scene;
  scene.nodes.push_back(0);
  model.scenes.push_back(scene);
  model.defaultScene = 0;
  model.asset.version = "2.0";
  model.asset.generator = "isostream";

  tinygltf::TinyGLTF writer;
  if (!writer.WriteGltfSceneToFile(&model, path, false, false, false, true))
    throw std::runtime_error(path + ": glTF write failed");
}

}  // namespace isostream
