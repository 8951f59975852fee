#include "worker/segmentation/visualize.h"

#include <algorithm>
#include <cmath>

namespace matscan::segmentation {
namespace {

constexpr Colour kDark = {24, 24, 24};

void Fill(RgbImage& im, int x0, int y0, int w, int h, Colour c) {
  for (int y = std::max(0, y0); y < std::min(im.height, y0 + h); ++y) {
    for (int x = std::max(0, x0); x < std::min(im.width, x0 + w); ++x) {
      uint8_t* p = im.pixel(x, y);
      p[0] = c[0], p[1] = c[1], p[2] = c[2];
    }
  }
}

RgbImage Blank(int w, int h, Colour c) {
  RgbImage im{w, h, std::vector<uint8_t>(size_t(w) * h * 3)};
  Fill(im, 0, 0, w, h, c);
  return im;
}

// The rows shown: every region if they fit, else an even subsample (in the
// given order, so clusters stay together).
std::vector<int> ShownRows(const std::vector<int>& order, int max_rows) {
  if (static_cast<int>(order.size()) <= max_rows) return order;
  std::vector<int> rows;
  for (int i = 0; i < max_rows; ++i) rows.push_back(order[size_t(i) * order.size() / max_rows]);
  return rows;
}

struct PlotGeometry {
  std::vector<int> rows;
  int row_height;
  int cell_width;
  double gain;
};

PlotGeometry Geometry(const RegionStrips& s, const std::vector<int>& order, const StripPlotStyle& style) {
  PlotGeometry g;
  g.rows = ShownRows(order, std::max(1, style.target_height));
  g.row_height = std::clamp(style.target_height / std::max<int>(1, g.rows.size()), 1, 16);
  g.cell_width = std::clamp(style.target_width / std::max(1, s.num_images), 1, 48);
  double peak = 0;
  for (double v : s.strips) peak = std::max(peak, v);
  g.gain = style.normalise && peak > 0 ? 1.0 / peak : 1.0;
  return g;
}

void DrawStrips(RgbImage& im, int x0, const RegionStrips& s, const PlotGeometry& g) {
  const int n = s.num_images;
  for (size_t row = 0; row < g.rows.size(); ++row) {
    const double* strip = &s.strips[size_t(g.rows[row]) * 3 * n];
    for (int i = 0; i < n; ++i) {
      Fill(im, x0 + i * g.cell_width, int(row) * g.row_height, g.cell_width, g.row_height,
           ToColour({strip[3 * i] * g.gain, strip[3 * i + 1] * g.gain, strip[3 * i + 2] * g.gain}));
    }
  }
}

constexpr int kBar = 14;  // width of the cluster bar

void DrawClusterBar(RgbImage& im, const PlotGeometry& g, const std::vector<uint32_t>& cluster,
                    const std::vector<Colour>& cluster_colour) {
  for (size_t row = 0; row < g.rows.size(); ++row) {
    const uint32_t c = cluster[g.rows[row]];
    Fill(im, 0, int(row) * g.row_height, kBar - 2, g.row_height, cluster_colour[c]);
    if (row > 0 && cluster[g.rows[row - 1]] != c) Fill(im, 0, int(row) * g.row_height, kBar - 2, 1, kDark);
  }
}

std::vector<Colour> ClusterColours(const RegionStrips& s, const std::vector<uint32_t>& cluster) {
  uint32_t count = 0;
  for (uint32_t c : cluster) count = std::max(count, c + 1);
  std::vector<std::array<double, 3>> sum(count, {0, 0, 0});
  std::vector<double> weight(count, 0);
  for (int r = 0; r < s.num_regions(); ++r) {
    for (int c = 0; c < 3; ++c) sum[cluster[r]][c] += s.mean_colour[r][c] * s.sizes[r];
    weight[cluster[r]] += s.sizes[r];
  }
  std::vector<Colour> out(count);
  for (uint32_t c = 0; c < count; ++c) {
    out[c] = ToColour({sum[c][0] / weight[c], sum[c][1] / weight[c], sum[c][2] / weight[c]});
  }
  return out;
}

}  // namespace

Colour RandomColour(uint32_t id) {
  uint64_t z = uint64_t{id} * 0x9E3779B97F4A7C15ull + 0x632BE59BD9B4E019ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z ^= z >> 31;
  // Channels in [40, 255): never black or grey-dark, so regions stand out
  // from the background and the masked grey.
  return {static_cast<uint8_t>(40 + z % 215), static_cast<uint8_t>(40 + (z >> 16) % 215),
          static_cast<uint8_t>(40 + (z >> 32) % 215)};
}

Colour ToColour(const std::array<double, 3>& rgb) {
  Colour c;
  for (int k = 0; k < 3; ++k) c[k] = static_cast<uint8_t>(std::lround(std::clamp(rgb[k], 0.0, 1.0) * 255));
  return c;
}

RgbImage PaintLabels(const LabelImage& labels, const std::vector<Colour>& colour_of_label, Colour background) {
  RgbImage im{labels.width, labels.height, std::vector<uint8_t>(labels.pixels() * 3)};
  for (size_t p = 0; p < labels.pixels(); ++p) {
    const uint32_t l = labels.labels[p];
    const Colour c = (l != 0 && l < colour_of_label.size()) ? colour_of_label[l] : background;
    im.rgb[3 * p] = c[0], im.rgb[3 * p + 1] = c[1], im.rgb[3 * p + 2] = c[2];
  }
  return im;
}

std::vector<Colour> MeanColourOfLabels(const RegionStrips& s) {
  uint32_t max_label = 0;
  for (uint32_t l : s.label_ids) max_label = std::max(max_label, l);
  std::vector<Colour> out(size_t(max_label) + 1, Colour{128, 128, 128});
  for (int r = 0; r < s.num_regions(); ++r) out[s.label_ids[r]] = ToColour(s.mean_colour[r]);
  return out;
}

std::vector<int> ClusterOrder(int num_regions, const std::vector<uint32_t>* cluster) {
  std::vector<int> order(num_regions);
  for (int r = 0; r < num_regions; ++r) order[r] = r;
  if (cluster) {
    // Clusters are numbered in order of their first region already.
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return (*cluster)[a] < (*cluster)[b]; });
  }
  return order;
}

RgbImage StripPlot(const RegionStrips& s, const std::vector<uint32_t>* cluster, const StripPlotStyle& style) {
  const PlotGeometry g = Geometry(s, ClusterOrder(s.num_regions(), cluster), style);
  const int x0 = cluster ? kBar : 0;
  RgbImage im = Blank(x0 + g.cell_width * std::max(1, s.num_images),
                      std::max(1, g.row_height * static_cast<int>(g.rows.size())), kDark);
  if (cluster) DrawClusterBar(im, g, *cluster, ClusterColours(s, *cluster));
  DrawStrips(im, x0, s, g);
  return im;
}

RgbImage ClusterPicture(const RegionStrips& s, const std::vector<uint32_t>& cluster, StripDistance distance,
                        const StripPlotStyle& style) {
  const PlotGeometry g = Geometry(s, ClusterOrder(s.num_regions(), &cluster), style);
  const int rows = static_cast<int>(g.rows.size());
  const int plot_width = kBar + g.cell_width * std::max(1, s.num_images);
  constexpr int kGap = 12;
  const int cell = g.row_height;  // square cells on the plot's rows
  RgbImage im = Blank(plot_width + kGap + cell * rows, std::max(1, cell * rows), kDark);
  DrawClusterBar(im, g, cluster, ClusterColours(s, cluster));
  DrawStrips(im, kBar, s, g);

  const int dims = 3 * s.num_images;
  std::vector<double> d(size_t(rows) * rows, 0);
  double peak = 0;
  for (int a = 0; a < rows; ++a) {
    for (int b = a + 1; b < rows; ++b) {
      const double v = StripDistanceOf(&s.strips[size_t(g.rows[a]) * dims], &s.strips[size_t(g.rows[b]) * dims],
                                        dims, 3, distance);
      d[size_t(a) * rows + b] = d[size_t(b) * rows + a] = v;
      peak = std::max(peak, v);
    }
  }
  const int x0 = plot_width + kGap;
  for (int a = 0; a < rows; ++a) {
    for (int b = 0; b < rows; ++b) {
      Colour c;
      if (cluster[g.rows[a]] == cluster[g.rows[b]]) {
        c = ToColour(s.mean_colour[g.rows[a]]);  // inside a cluster's square
      } else {
        const auto v = static_cast<uint8_t>(std::lround(peak > 0 ? 255 * d[size_t(a) * rows + b] / peak : 0));
        c = {v, v, v};
      }
      Fill(im, x0 + b * cell, a * cell, cell, cell, c);
    }
  }
  // Outline every cluster's square so that neighbouring clusters of similar
  // colour stay apart.
  const Colour kOutline = {235, 235, 235};
  for (int a = 0; a < rows;) {
    int b = a;
    while (b < rows && cluster[g.rows[b]] == cluster[g.rows[a]]) ++b;
    const int x = x0 + a * cell, y = a * cell, side = (b - a) * cell;
    if (b - a > 1 || cell >= 4) {
      Fill(im, x, y, side, 1, kOutline);
      Fill(im, x, y + side - 1, side, 1, kOutline);
      Fill(im, x, y, 1, side, kOutline);
      Fill(im, x + side - 1, y, 1, side, kOutline);
    }
    a = b;
  }
  return im;
}

RgbImage SideBySide(const std::vector<const RgbImage*>& images, int gap) {
  int w = 0, h = 0;
  for (const RgbImage* im : images) w += im->width, h = std::max(h, im->height);
  w += gap * std::max<int>(0, images.size() - 1);
  RgbImage out = Blank(std::max(1, w), std::max(1, h), kDark);
  int x0 = 0;
  for (const RgbImage* im : images) {
    for (int y = 0; y < im->height; ++y) std::copy(im->pixel(0, y), im->pixel(0, y) + 3 * im->width, out.pixel(x0, y));
    x0 += im->width + gap;
  }
  return out;
}

RgbImage Stacked(const std::vector<const RgbImage*>& images, int gap) {
  int w = 0, h = 0;
  for (const RgbImage* im : images) h += im->height, w = std::max(w, im->width);
  h += gap * std::max<int>(0, images.size() - 1);
  RgbImage out = Blank(std::max(1, w), std::max(1, h), kDark);
  int y0 = 0;
  for (const RgbImage* im : images) {
    for (int y = 0; y < im->height; ++y) std::copy(im->pixel(0, y), im->pixel(0, y) + 3 * im->width, out.pixel(0, y0 + y));
    y0 += im->height + gap;
  }
  return out;
}

}  // namespace matscan::segmentation
