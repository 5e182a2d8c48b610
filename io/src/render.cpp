// render.cpp: perspective camera fitted to the mesh bounds, scanline-free
// triangle rasterization over each triangle's pixel bounding box.
#include "isostream/io/render.hpp"

#include <png.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>

namespace isostream {

std::size_t Image::foreground_pixels() const {
  if (rgb.size() < 3) return 0;
  std::size_t n = 0;
  for (std::size_t i = 0; i < rgb.size(); i += 3)
    if (rgb[i] != rgb[0] || rgb[i + 1] != rgb[1] || rgb[i + 2] != rgb[2]) ++n;
  return n;
}

Vec3 colormap(double t) {
  static const Vec3 anchors[] = {{0.267, 0.005, 0.329}, {0.283, 0.141, 0.458}, {0.254, 0.265, 0.530},
                                 {0.207, 0.372, 0.553}, {0.164, 0.471, 0.558}, {0.128, 0.567, 0.551},
                                 {0.135, 0.659, 0.518}, {0.267, 0.749, 0.441}, {0.478, 0.821, 0.318},
                                 {0.741, 0.873, 0.150}, {0.993, 0.906, 0.144}};
  t = std::clamp(t, 0.0, 1.0) * 10;
  const int i = std::min(9, int(t));
  const double f = t - i;
  return (1 - f) * anchors[i] + f * anchors[i + 1];
}

Image render_mesh(const Mesh& m, const RenderOptions& o) {
  Image img;
  img.width = o.width;
  img.height = o.height;
  img.rgb.resize(std::size_t(o.width) * o.height * 3);
  for (std::size_t i = 0; i < img.rgb.size(); i += 3)
    for (int c = 0; c < 3; ++c) img.rgb[i + std::size_t(c)] = o.background[std::size_t(c)];
  if (m.triangles.empty()) return img;

  Vec3 lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
  for (const Vec3f& p : m.positions)
    for (int a = 0; a < 3; ++a) { lo[a] = std::min(lo[a], double((&p.x)[a])); hi[a] = std::max(hi[a], double((&p.x)[a])); }
  const Vec3 center = 0.5 * (lo + hi);
  const double radius = std::max(1e-12, 0.5 * norm(hi - lo));
  const double az = o.camera.azimuth_deg * M_PI / 180, el = o.camera.elevation_deg * M_PI / 180;
  const Vec3 dir{std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};  // towards the eye
  const double fov = o.camera.fov_deg * M_PI / 180;
  const double dist = radius / std::sin(fov / 2) / std::max(1e-6, o.camera.zoom);
  const Vec3 eye = center + dist * dir;
  const Vec3 fwd = -1.0 * dir;
  Vec3 up{0, 0, 1};
  if (std::abs(dot(up, fwd)) > 0.99) up = {0, 1, 0};
  const Vec3 right = normalized(cross(fwd, up));
  const Vec3 cam_up = cross(right, fwd);
  const double f = 0.5 * o.height / std::tan(fov / 2);

  // Project every vertex once.
  const std::size_t nv = m.vertex_count();
  std::vector<double> sx(nv), sy(nv), sz(nv);
  for (std::size_t i = 0; i < nv; ++i) {
    const Vec3 d = to_d(m.positions[i]) - eye;
    const double z = dot(d, fwd);
    sz[i] = z;
    sx[i] = 0.5 * o.width + f * dot(d, right) / std::max(z, 1e-9);
    sy[i] = 0.5 * o.height - f * dot(d, cam_up) / std::max(z, 1e-9);
  }
  std::vector<double> zbuf(std::size_t(o.width) * o.height, std::numeric_limits<double>::infinity());
  const Vec3 light = normalized(dir + 0.4 * cam_up + 0.3 * right);
  const bool have_normals = m.normals.size() == nv;

  for (std::size_t t = 0; t + 2 < m.triangles.size(); t += 3) {
    const std::uint32_t a = m.triangles[t], b = m.triangles[t + 1], c = m.triangles[t + 2];
    if (sz[a] <= 0 || sz[b] <= 0 || sz[c] <= 0) continue;
    const double area = (sx[b] - sx[a]) * (sy[c] - sy[a]) - (sx[c] - sx[a]) * (sy[b] - sy[a]);
    if (std::abs(area) < 1e-12) continue;
    const int x0 = std::max(0, int(std::floor(std::min({sx[a], sx[b], sx[c]}))));
    const int x1 = std::min(o.width - 1, int(std::ceil(std::max({sx[a], sx[b], sx[c]}))));
    const int y0 = std::max(0, int(std::floor(std::min({sy[a], sy[b], sy[c]}))));
    const int y1 = std::min(o.height - 1, int(std::ceil(std::max({sy[a], sy[b], sy[c]}))));
    const Vec3 face = normalized(cross(to_d(m.positions[b]) - to_d(m.positions[a]), to_d(m.positions[c]) - to_d(m.positions[a])));
    const Vec3 na = have_normals ? normalized(to_d(m.normals[a])) : face;
    const Vec3 nb = have_normals ? normalized(to_d(m.normals[b])) : face;
    const Vec3 nc = have_normals ? normalized(to_d(m.normals[c])) : face;
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        const double px = x + 0.5, py = y + 0.5;
        const double w0 = ((sx[b] - px) * (sy[c] - py) - (sx[c] - px) * (sy[b] - py)) / area;
        const double w1 = ((sx[c] - px) * (sy[a] - py) - (sx[a] - px) * (sy[c] - py)) / area;
        const double w2 = 1 - w0 - w1;
        if (w0 < 0 || w1 < 0 || w2 < 0) continue;
        const double z = w0 * sz[a] + w1 * sz[b] + w2 * sz[c];
        const std::size_t pix = std::size_t(y) * o.width + x;
        if (z >= zbuf[pix]) continue;
        zbuf[pix] = z;
        Vec3 n = w0 * na + w1 * nb + w2 * nc;
        Vec3 color = o.base_color;
        if (o.vertex_colors && o.vertex_colors->size() == nv) {
          color = w0 * (*o.vertex_colors)[a] + w1 * (*o.vertex_colors)[b] + w2 * (*o.vertex_colors)[c];
        } else if (o.show_inferred && m.flags.size() == nv) {
          auto tint = [&](std::uint32_t v) { return (m.flags[v] & kVertexInferred) ? o.inferred_color : o.base_color; };
          color = w0 * tint(a) + w1 * tint(b) + w2 * tint(c);
        }
        // The nearest vertex decides "undefined": shading cannot hide it.
        const std::uint32_t nearest = w0 >= w1 && w0 >= w2 ? a : (w1 >= w2 ? b : c);
        const bool undefined = have_normals && norm(to_d(m.normals[nearest])) == 0;
        if (norm(n) < 1e-9) n = face;
        n = normalized(n);
        const Vec3 view = normalized(eye - (w0 * to_d(m.positions[a]) + w1 * to_d(m.positions[b]) + w2 * to_d(m.positions[c])));
        if (dot(n, view) < 0) n = -1.0 * n;  // two-sided
        const double diff = std::max(0.0, dot(n, light));
        const Vec3 hv = normalized(light + view);
        const double spec = std::pow(std::max(0.0, dot(n, hv)), 40);
        Vec3 rgb = undefined ? o.undefined_color : (0.12 + 0.78 * diff) * color + Vec3{0.25 * spec, 0.25 * spec, 0.25 * spec};
        for (int ch = 0; ch < 3; ++ch)
          img.rgb[pix * 3 + std::size_t(ch)] = std::uint8_t(std::clamp(rgb[ch], 0.0, 1.0) * 255 + 0.5);
      }
  }
  return img;
}

Image side_by_side(const std::vector<Image>& images) {
  Image out;
  const int gap = 6;
  for (const auto& i : images) { out.width += i.width + gap; out.height = std::max(out.height, i.height); }
  out.width = std::max(0, out.width - gap);
  out.rgb.assign(std::size_t(out.width) * out.height * 3, 255);
  int x0 = 0;
  for (const auto& i : images) {
    for (int y = 0; y < i.height; ++y)
      std::copy_n(i.rgb.begin() + std::ptrdiff_t(std::size_t(y) * i.width * 3), std::size_t(i.width) * 3,
                  out.rgb.begin() + std::ptrdiff_t((std::size_t(y) * out.width + x0) * 3));
    x0 += i.width + gap;
  }
  return out;
}

void write_png(const Image& img, const std::string& path) {
  FILE* fp = std::fopen(path.c_str(), "wb");
  if (!fp) throw std::runtime_error(path + ": cannot open for writing");
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!png || !info || setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    std::fclose(fp);
    throw std::runtime_error(path + ": PNG write failed");
  }
  png_init_io(png, fp);
  png_set_IHDR(png, info, png_uint_32(img.width), png_uint_32(img.height), 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  for (int y = 0; y < img.height; ++y)
    png_write_row(png, const_cast<png_bytep>(img.rgb.data() + std::size_t(y) * img.width * 3));
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  if (std::fclose(fp) != 0) throw std::runtime_error(path + ": PNG write failed");
}

}  // namespace isostream
