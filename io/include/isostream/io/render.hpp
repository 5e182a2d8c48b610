// render.hpp: a small deterministic software rasterizer (z-buffer, Phong
// shading with interpolated vertex normals, two-sided lighting) and PNG
// output. Used for the evaluation figures and by the dashboard; no GPU.
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "isostream/mesh.hpp"

namespace isostream {

struct Camera {
  double azimuth_deg = 35;     // around +z, from +x
  double elevation_deg = 25;   // above the xy plane
  double zoom = 1.0;           // > 1 moves closer
  double fov_deg = 30;
};

struct RenderOptions {
  int width = 640, height = 480;
  Camera camera;
  Vec3 base_color{0.85, 0.72, 0.55};
  std::array<std::uint8_t, 3> background{28, 30, 36};
  // Per-vertex colours instead of base_color (e.g. an error colour map).
  const std::vector<Vec3>* vertex_colors = nullptr;
  // Vertices with an undefined (zero) normal are shaded with this colour so
  // estimator failures are visible.
  Vec3 undefined_color{1.0, 0.0, 1.0};
  // Vertices flagged kVertexInferred (resting on held or estimated samples)
  // get this colour, so a dashboard shows what is not measured.
  bool show_inferred = true;
  Vec3 inferred_color{0.42, 0.62, 0.95};
};

struct Image {
  int width = 0, height = 0;
  std::vector<std::uint8_t> rgb;  // row-major, top row first
  std::size_t foreground_pixels() const;
};

Image render_mesh(const Mesh& mesh, const RenderOptions& options);
// Images side by side (equal heights), separated by a thin gap.
Image side_by_side(const std::vector<Image>& images);
void write_png(const Image& image, const std::string& path);

// A perceptual blue-to-yellow ramp for t in [0, 1] (viridis-like, from its
// published anchor colours).
Vec3 colormap(double t);

}  // namespace isostream
