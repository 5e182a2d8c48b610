// Mesh files: PLY round trip and a GLB read back by an independent reader
// (tinygltf), checking counts, positions, normals and indices.
#include <gtest/gtest.h>
#include <tiny_gltf.h>

#include <cstring>
#include <filesystem>

#include "isostream/fields.hpp"
#include "isostream/io/mesh_io.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/normals.hpp"

namespace isostream {
namespace {

Mesh sphere_mesh() {
  const Grid g = sample_field(Field::Sphere, 20);
  const Classes c = classify(g, 0);
  Mesh m = extract(g, c, 0);
  estimate_mesh_normals(g, c, 0, m, NormalOptions{});
  return m;
}

std::string temp(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("isostream-" + std::to_string(::getpid()) + "-" + name)).string();
}

template <class T> const T* accessor_data(const tinygltf::Model& model, int index, std::size_t& count) {
  const auto& acc = model.accessors[std::size_t(index)];
  const auto& view = model.bufferViews[std::size_t(acc.bufferView)];
  count = acc.count;
  return reinterpret_cast<const T*>(model.buffers[std::size_t(view.buffer)].data.data() + view.byteOffset + acc.byteOffset);
}

TEST(MeshIo, GlbIsReadBackByTinygltfWithTheSameArrays) {
  const Mesh m = sphere_mesh();
  ASSERT_GT(m.triangle_count(), 100u);
  const std::string path = temp("sphere.glb");
  write_glb(m, path);
  tinygltf::TinyGLTF loader;
  tinygltf::Model model;
  std::string err, warn;
  ASSERT_TRUE(loader.LoadBinaryFromFile(&model, &err, &warn, path)) << err;
  ASSERT_EQ(model.meshes.size(), 1u);
  const auto& prim = model.meshes[0].primitives.at(0);
  std::size_t n = 0, nn = 0, ni = 0;
  const float* pos = accessor_data<float>(model, prim.attributes.at("POSITION"), n);
  const float* nor = accessor_data<float>(model, prim.attributes.at("NORMAL"), nn);
  EXPECT_EQ(n, m.vertex_count());
  EXPECT_EQ(nn, m.vertex_count());
  for (std::size_t i = 0; i < n; i += 97) {
    EXPECT_EQ(pos[3 * i + 0], m.positions[i].x);
    EXPECT_EQ(pos[3 * i + 2], m.positions[i].z);
    EXPECT_NEAR(nor[3 * i] * nor[3 * i] + nor[3 * i + 1] * nor[3 * i + 1] + nor[3 * i + 2] * nor[3 * i + 2], 1.0, 1e-5);
  }
  const auto& iacc = model.accessors[std::size_t(prim.indices)];
  ASSERT_EQ(iacc.componentType, TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT);
  const std::uint32_t* idx = accessor_data<std::uint32_t>(model, prim.indices, ni);
  ASSERT_EQ(ni, m.triangles.size());
  EXPECT_EQ(0, std::memcmp(idx, m.triangles.data(), ni * 4));
  std::filesystem::remove(path);
}

TEST(MeshIo, PlyRoundTrips) {
  const Mesh m = sphere_mesh();
  const std::string path = temp("sphere.ply");
  write_ply(m, path);
  const Mesh r = read_ply(path);
  EXPECT_EQ(r.vertex_count(), m.vertex_count());
  EXPECT_EQ(r.triangles, m.triangles);
  EXPECT_EQ(r.positions[5].y, m.positions[5].y);
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace isostream
