#include "worker/analysis/map_output.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>

#include "worker/segmentation/image_segmentation.h"
#include "worker/segmentation/region_stats.h"
#include "worker/segmentation/visualize.h"

namespace matscan::analysis {
namespace {

void CheckMap(const Dataset& d, const MaterialMap& map) {
  if (map.point_region_size() * 3 != d.points_size()) {
    throw std::invalid_argument("material map: point_region is not parallel to the Dataset's points");
  }
  for (uint32_t r : map.point_region()) {
    if (r == 0 || r > static_cast<uint32_t>(map.regions_size())) {
      throw std::invalid_argument("material map: point_region " + std::to_string(r) + " is not a region");
    }
  }
}

// 255 * (v / 255)^(1/2.2): a linear byte gamma-encoded for display.
const std::array<double, 256>& GammaEncoded() {
  static const std::array<double, 256> table = [] {
    std::array<double, 256> t{};
    for (int v = 0; v < 256; ++v) t[v] = 255 * std::pow(v / 255.0, 1 / 2.2);
    return t;
  }();
  return table;
}

}  // namespace

std::array<uint8_t, 3> MaterialColour(uint32_t id) {
  static const std::array<uint8_t, 3> kPalette[] = {
      {230, 25, 75},   {60, 180, 75},  {255, 225, 25}, {0, 130, 200},  {245, 130, 48},  {145, 30, 180},
      {70, 240, 240},  {240, 50, 230}, {210, 245, 60}, {250, 190, 212}, {0, 128, 128},  {220, 190, 255},
      {170, 110, 40},  {255, 250, 200}, {128, 0, 0},   {170, 255, 195}, {128, 128, 0},  {255, 215, 180},
      {0, 0, 128}};
  if (id == 0) return {128, 128, 128};
  return kPalette[(id - 1) % (sizeof kPalette / sizeof kPalette[0])];
}

std::map<uint32_t, std::string> MaterialNames(const MaterialMap& map) {
  std::map<uint32_t, std::string> names;
  for (const MapMaterial& m : map.materials()) names[m.id()] = m.name();
  names[0] = "unknown";
  return names;
}

std::vector<uint32_t> PointMaterials(const MaterialMap& map) {
  std::vector<uint32_t> out(map.point_region_size());
  for (int i = 0; i < map.point_region_size(); ++i) {
    const uint32_t r = map.point_region(i);
    out[i] = r >= 1 && r <= static_cast<uint32_t>(map.regions_size()) ? map.regions(static_cast<int>(r - 1)).material_id() : 0;
  }
  return out;
}

geometry::PlyCloud CloudOfMap(const Dataset& d, const MaterialMap& map) {
  CheckMap(d, map);
  geometry::PlyCloud cloud;
  const size_t n = d.points_size() / 3;
  const std::vector<uint32_t> material = PointMaterials(map);
  cloud.vertices.resize(n);
  for (size_t i = 0; i < n; ++i) {
    geometry::PlyVertex& v = cloud.vertices[i];
    v.x = d.points(3 * i);
    v.y = d.points(3 * i + 1);
    v.z = d.points(3 * i + 2);
    v.nx = d.normals(3 * i);
    v.ny = d.normals(3 * i + 1);
    v.nz = d.normals(3 * i + 2);
    const auto c = MaterialColour(material[i]);
    v.red = c[0];
    v.green = c[1];
    v.blue = c[2];
    v.region = static_cast<int32_t>(map.point_region(static_cast<int>(i)));
    v.material = static_cast<int32_t>(material[i]);
  }
  for (int t = 0; t + 2 < d.triangles_size(); t += 3) {
    cloud.faces.push_back({d.triangles(t), d.triangles(t + 1), d.triangles(t + 2)});
  }
  for (const auto& [id, name] : MaterialNames(map)) cloud.materials[static_cast<int32_t>(id)] = name;
  return cloud;
}

segmentation::RgbImage ViewPicture(const Dataset& d, const MaterialMap& map, int view_index,
                                   const segmentation::RgbImage& background, const segmentation::LabelImage& labels) {
  CheckMap(d, map);
  if (view_index < 0 || view_index >= d.views_size()) throw std::invalid_argument("view picture: no such view");
  const CameraView& view = d.views(view_index);
  const int w = background.width, h = background.height;
  const bool use_labels = labels.width == w && labels.height == h && !labels.labels.empty();
  const std::vector<uint32_t> material = PointMaterials(map);
  // Region per pixel: the points' own pixels, and with labels every pixel of
  // an image segment takes the region most of its points have.
  std::vector<uint32_t> region(static_cast<size_t>(w) * h, 0);
  int x0 = w, y0 = h, x1 = -1, y1 = -1;
  std::map<uint32_t, std::map<uint32_t, uint32_t>> votes;  // label -> region -> points
  std::map<uint32_t, size_t> view_material_points;
  for (int j = 0; j < view.point_index_size(); ++j) {
    const long x = std::lround(view.pixel(2 * j)), y = std::lround(view.pixel(2 * j + 1));
    if (x < 0 || y < 0 || x >= w || y >= h) continue;
    const uint32_t point = view.point_index(j);
    const uint32_t r = map.point_region(static_cast<int>(point));
    region[static_cast<size_t>(y) * w + x] = r;
    ++view_material_points[material[point]];
    if (use_labels) {
      const uint32_t l = labels.labels[static_cast<size_t>(y) * w + x];
      if (l) ++votes[l][r];
    }
    x0 = std::min<int>(x0, x), y0 = std::min<int>(y0, y), x1 = std::max<int>(x1, x), y1 = std::max<int>(y1, y);
  }
  if (use_labels) {
    std::map<uint32_t, uint32_t> region_of_label;
    for (const auto& [l, rs] : votes) {
      region_of_label[l] = std::max_element(rs.begin(), rs.end(), [](auto& a, auto& b) { return a.second < b.second; })->first;
    }
    for (size_t p = 0; p < region.size(); ++p) {
      if (region[p] || !labels.labels[p]) continue;
      auto it = region_of_label.find(labels.labels[p]);
      if (it != region_of_label.end()) region[p] = it->second;
    }
  }
  // Display: the linear frame gamma-encoded and dimmed, materials over it.
  cv::Mat img(h, w, CV_8UC3);
  const std::array<double, 256>& gamma = GammaEncoded();
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const size_t p = static_cast<size_t>(y) * w + x;
      cv::Vec3b& out = img.at<cv::Vec3b>(y, x);
      for (int c = 0; c < 3; ++c) {
        double v = gamma[background.rgb[3 * p + c]] * 0.7;
        if (region[p]) {
          const auto mc = MaterialColour(map.regions(static_cast<int>(region[p] - 1)).material_id());
          v = 0.4 * v + 0.6 * mc[c];
        }
        out[2 - c] = static_cast<uint8_t>(std::clamp(v, 0.0, 255.0));  // BGR
      }
    }
  }
  // Region outlines.
  for (int y = 0; y + 1 < h; ++y) {
    for (int x = 0; x + 1 < w; ++x) {
      const size_t p = static_cast<size_t>(y) * w + x;
      if (!region[p]) continue;
      if ((region[p + 1] && region[p + 1] != region[p]) || (region[p + w] && region[p + w] != region[p])) {
        img.at<cv::Vec3b>(y, x) = cv::Vec3b(0, 0, 0);
      }
    }
  }
  // Crop to the object with a margin (the whole frame when it has no points).
  cv::Rect crop(0, 0, w, h);
  if (x1 >= 0) {
    const int m = std::max(16, (x1 - x0) / 10);
    crop = cv::Rect(std::max(0, x0 - m), std::max(0, y0 - m), 0, 0);
    crop.width = std::min(w, x1 + m + 1) - crop.x;
    crop.height = std::min(h, y1 + m + 1) - crop.y;
  }
  // At least 360 pixels tall so the legend fits and the text is legible.
  cv::Mat object = img(crop).clone();
  if (object.rows < 360) {
    const double s = 360.0 / object.rows;
    cv::resize(object, object, cv::Size(), s, s, cv::INTER_NEAREST);
  }
  // Region ids at the centre of each large region in this view.
  {
    const double sx = static_cast<double>(object.cols) / crop.width, sy = static_cast<double>(object.rows) / crop.height;
    std::map<uint32_t, std::array<double, 3>> centre;
    for (int y = crop.y; y < crop.y + crop.height; ++y) {
      for (int x = crop.x; x < crop.x + crop.width; ++x) {
        const uint32_t r = region[static_cast<size_t>(y) * w + x];
        if (!r) continue;
        auto& c = centre[r];
        c[0] += x, c[1] += y, c[2] += 1;
      }
    }
    size_t total = 0;
    for (auto& [r, c] : centre) total += static_cast<size_t>(c[2]);
    for (auto& [r, c] : centre) {
      if (c[2] < 0.02 * total) continue;
      const cv::Point at(static_cast<int>((c[0] / c[2] - crop.x) * sx) - 8, static_cast<int>((c[1] / c[2] - crop.y) * sy) + 5);
      cv::putText(object, std::to_string(r), at, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
      cv::putText(object, std::to_string(r), at, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    }
  }
  // Legend.
  const int legend_w = 300, row = 24;
  const int rows_needed = 3 + static_cast<int>(view_material_points.size());
  const int height = std::max(object.rows, 16 + row * rows_needed);
  cv::Mat canvas(height, object.cols + legend_w, CV_8UC3, cv::Scalar(40, 40, 40));
  object.copyTo(canvas(cv::Rect(0, 0, object.cols, object.rows)));
  const int lx = object.cols + 12;
  size_t view_points = 0;
  for (auto& [m, c] : view_material_points) view_points += c;
  char text[160];
  std::snprintf(text, sizeof text, "view %d  %.1f deg  %zu points", view_index, view.turntable_angle_deg(), view_points);
  cv::putText(canvas, text, cv::Point(lx, 22), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  std::snprintf(text, sizeof text, "%s: %d regions", map.object().c_str(), map.regions_size());
  cv::putText(canvas, text, cv::Point(lx, 22 + row), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(200, 200, 200), 1, cv::LINE_AA);
  const std::map<uint32_t, std::string> names = MaterialNames(map);
  std::vector<std::pair<size_t, uint32_t>> order;
  for (auto& [m, c] : view_material_points) order.emplace_back(c, m);
  std::sort(order.rbegin(), order.rend());
  int y = 22 + 2 * row + 8;
  for (const auto& [count, m] : order) {
    const auto mc = MaterialColour(m);
    cv::rectangle(canvas, cv::Rect(lx, y - 14, 18, 18), cv::Scalar(mc[2], mc[1], mc[0]), cv::FILLED);
    cv::rectangle(canvas, cv::Rect(lx, y - 14, 18, 18), cv::Scalar(0, 0, 0), 1);
    std::snprintf(text, sizeof text, "%-14s %5.1f%%", (names.count(m) ? names.at(m) : "material " + std::to_string(m)).c_str(), view_points ? 100.0 * count / view_points : 0.0);
    cv::putText(canvas, text, cv::Point(lx + 26, y), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    y += row;
  }
  segmentation::RgbImage out;
  out.width = canvas.cols;
  out.height = canvas.rows;
  out.rgb.resize(static_cast<size_t>(out.width) * out.height * 3);
  for (int yy = 0; yy < canvas.rows; ++yy) {
    for (int x = 0; x < canvas.cols; ++x) {
      const cv::Vec3b& p = canvas.at<cv::Vec3b>(yy, x);
      uint8_t* o = out.pixel(x, yy);
      o[0] = p[2], o[1] = p[1], o[2] = p[0];
    }
  }
  return out;
}

segmentation::RgbImage SegmentationFigure(const std::vector<segmentation::RgbImage>& frames,
                                          const segmentation::Mask& mask) {
  using namespace segmentation;
  const RgbImage mean = MeanImage(frames);
  // Display the original gamma-encoded.
  RgbImage original = mean;
  for (uint8_t& v : original.rgb) v = static_cast<uint8_t>(std::lround(GammaEncoded()[v]));
  auto paint = [&](const StackSegmentation& s) {
    std::vector<Colour> colours(s.num_regions() + 1);
    for (uint32_t r = 1; r <= s.num_regions(); ++r) colours[r] = RandomColour(r);
    return PaintLabels(s.labels, colours, {0, 0, 0});
  };
  StackSegmentationOptions options;
  std::vector<RgbImage> panels{original};
  const std::vector<RgbImage> single{frames[0]};
  panels.push_back(paint(SegmentImageStack(single, &mask, options)));
  for (StackMetric m : {StackMetric::kMean, StackMetric::kMedian, StackMetric::kMax}) {
    options.metric = m;
    panels.push_back(paint(SegmentImageStack(frames, &mask, options)));
  }
  // Crop every panel to the mask's bounding box.
  int x0 = mask.width, y0 = mask.height, x1 = -1, y1 = -1;
  for (int y = 0; y < mask.height; ++y) {
    for (int x = 0; x < mask.width; ++x) {
      if (!mask.inside[static_cast<size_t>(y) * mask.width + x]) continue;
      x0 = std::min(x0, x), y0 = std::min(y0, y), x1 = std::max(x1, x), y1 = std::max(y1, y);
    }
  }
  if (x1 < 0) x0 = 0, y0 = 0, x1 = mask.width - 1, y1 = mask.height - 1;
  std::vector<RgbImage> cropped;
  for (const RgbImage& p : panels) {
    RgbImage c;
    c.width = x1 - x0 + 1;
    c.height = y1 - y0 + 1;
    c.rgb.resize(static_cast<size_t>(c.width) * c.height * 3);
    for (int y = 0; y < c.height; ++y) {
      std::copy_n(p.pixel(x0, y0 + y), 3 * c.width, c.pixel(0, y));
    }
    cropped.push_back(std::move(c));
  }
  std::vector<const RgbImage*> ptrs;
  for (const RgbImage& c : cropped) ptrs.push_back(&c);
  return SideBySide(ptrs);
}

}  // namespace matscan::analysis
