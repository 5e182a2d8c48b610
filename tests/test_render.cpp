// The software renderer: it draws the surface, is deterministic, and shows
// undefined normals in their own colour instead of hiding them.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <unistd.h>

#include "isostream/fields.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/normals.hpp"
#include "isostream/io/render.hpp"

namespace isostream {
namespace {

Mesh sphere_mesh() {
  const Grid g = sample_field(Field::Sphere, 24);
  const Classes c = classify(g, 0);
  Mesh m = extract(g, c, 0);
  estimate_mesh_normals(g, c, 0, m, NormalOptions{});
  return m;
}

std::size_t count_color(const Image& img, std::array<std::uint8_t, 3> rgb) {
  std::size_t n = 0;
  for (std::size_t i = 0; i + 2 < img.rgb.size(); i += 3)
    n += img.rgb[i] == rgb[0] && img.rgb[i + 1] == rgb[1] && img.rgb[i + 2] == rgb[2];
  return n;
}

TEST(Render, DrawsTheSurfaceDeterministically) {
  const Mesh m = sphere_mesh();
  RenderOptions o;
  o.width = 160;
  o.height = 120;
  const Image a = render_mesh(m, o), b = render_mesh(m, o);
  EXPECT_EQ(a.rgb, b.rgb);
  EXPECT_GT(a.foreground_pixels(), std::size_t(0.1 * 160 * 120));  // ~19 %: the fitted bounding sphere leaves a margin
  EXPECT_LT(a.foreground_pixels(), std::size_t(160 * 120));
  EXPECT_EQ(render_mesh(Mesh{}, o).foreground_pixels(), 0u);
  EXPECT_EQ(count_color(a, {255, 0, 255}), 0u);
}

TEST(Render, UndefinedNormalsAreShownNotHidden) {
  Mesh m = sphere_mesh();
  for (auto& n : m.normals) n = {};
  RenderOptions o;
  o.width = 160;
  o.height = 120;
  const Image img = render_mesh(m, o);
  EXPECT_EQ(count_color(img, {255, 0, 255}), img.foreground_pixels());
}

TEST(Render, WritesAPng) {
  const auto path = std::filesystem::temp_directory_path() / ("isostream_render_" + std::to_string(::getpid()) + ".png");
  RenderOptions o;
  o.width = 64;
  o.height = 48;
  write_png(render_mesh(sphere_mesh(), o), path.string());
  ASSERT_TRUE(std::filesystem::exists(path));
  std::ifstream in(path, std::ios::binary);
  char sig[8];
  in.read(sig, 8);
  EXPECT_EQ(std::string(sig + 1, 3), "PNG");
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace isostream
