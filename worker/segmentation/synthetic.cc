#include "worker/segmentation/synthetic.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <array>
#include <random>

namespace matscan::segmentation {

SyntheticStack RenderSyntheticStack(const SyntheticStackOptions& o) {
  std::mt19937_64 rng(o.seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const int w = o.width, h = o.height;
  const double cx = w / 2.0, cy = h / 2.0, rx = w * 0.42, ry = h * 0.42;

  struct Facet {
    double x, y;
    double n[3];
  };
  std::vector<Facet> facets;
  while (static_cast<int>(facets.size()) < o.facets) {
    const double x = cx + (2 * unit(rng) - 1) * rx, y = cy + (2 * unit(rng) - 1) * ry;
    if (std::pow((x - cx) / rx, 2) + std::pow((y - cy) / ry, 2) > 1) continue;
    // Normals within ~55 degrees of the camera axis (z towards the camera).
    const double tilt = unit(rng) * 0.95, az = unit(rng) * 2 * std::numbers::pi;
    facets.push_back({x, y, {std::sin(tilt) * std::cos(az), std::sin(tilt) * std::sin(az), std::cos(tilt)}});
  }
  std::vector<std::array<double, 3>> albedo(std::max(1, o.materials));
  for (auto& a : albedo) {
    for (double& c : a) c = 0.15 + 0.8 * unit(rng);
  }
  SyntheticStack s;
  s.facet_material.resize(facets.size());
  for (size_t f = 0; f < facets.size(); ++f) s.facet_material[f] = static_cast<int>(f % albedo.size());
  s.truth = {w, h, std::vector<uint32_t>(size_t(w) * h, 0)};
  s.object = {w, h, std::vector<uint8_t>(size_t(w) * h, 0)};
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      if (std::pow((x - cx) / rx, 2) + std::pow((y - cy) / ry, 2) > 1) continue;
      size_t best = 0;
      double best_d = 1e300;
      for (size_t f = 0; f < facets.size(); ++f) {
        const double d = std::pow(x - facets[f].x, 2) + std::pow(y - facets[f].y, 2);
        if (d < best_d) best_d = d, best = f;
      }
      s.truth.labels[size_t(y) * w + x] = static_cast<uint32_t>(best + 1);
      s.object.inside[size_t(y) * w + x] = 1;
    }
  }
  std::normal_distribution<double> noise(0.0, o.noise);
  const double el = o.light_elevation_deg * std::numbers::pi / 180;
  for (int i = 0; i < o.images; ++i) {
    const double az = 2 * std::numbers::pi * i / std::max(1, o.images);
    const double l[3] = {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el) + 0.5};
    const double ln = std::sqrt(l[0] * l[0] + l[1] * l[1] + l[2] * l[2]);
    RgbImage im{w, h, std::vector<uint8_t>(size_t(w) * h * 3)};
    for (size_t p = 0; p < im.pixels(); ++p) {
      const uint32_t f = s.truth.labels[p];
      double shade = 0.0;
      const std::array<double, 3>* a = nullptr;
      if (f != 0) {
        const Facet& fc = facets[f - 1];
        shade = o.ambient + std::max(0.0, (fc.n[0] * l[0] + fc.n[1] * l[1] + fc.n[2] * l[2]) / ln);
        a = &albedo[s.facet_material[f - 1]];
      }
      for (int c = 0; c < 3; ++c) {
        const double v = (a ? (*a)[c] * shade * 230 : 12) + noise(rng);
        im.rgb[3 * p + c] = static_cast<uint8_t>(std::clamp(std::lround(v), 0L, 255L));
      }
    }
    s.images.push_back(std::move(im));
  }
  return s;
}

RgbImage Figure22Image(int width, int height) {
  RgbImage im{width, height, std::vector<uint8_t>(size_t(width) * height * 3)};
  const int half = height / 2;
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      uint8_t v;
      if (y < half) {
        const bool box = x >= width / 4 && x < 3 * width / 4 && y >= half / 4 && y < 3 * half / 4;
        v = box ? 128 : 255;
      } else {
        v = static_cast<uint8_t>(std::lround(255.0 * (width - 1 - x) / std::max(1, width - 1)));
      }
      uint8_t* px = im.pixel(x, y);
      px[0] = px[1] = px[2] = v;
    }
  }
  return im;
}

}  // namespace matscan::segmentation
