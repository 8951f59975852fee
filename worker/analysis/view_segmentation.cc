#include "worker/analysis/view_segmentation.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <stdexcept>

#include "proto/message_io.h"
#include "storage/checksum.h"
#include "worker/segmentation/region_stats.h"

namespace matscan::analysis {
namespace {

// The Dataset's views are the capture's view numbers in ascending order
// (dataset_builder.cc); per view, the light frames in manifest order.
std::map<uint32_t, std::vector<int>> LightFramesByView(const CaptureManifest& manifest) {
  std::map<uint32_t, std::vector<int>> views;
  for (int i = 0; i < manifest.frames_size(); ++i) {
    const CapturedFrame& f = manifest.frames(i);
    std::vector<int>& lights = views[f.view()];
    if (f.kind() == CapturedFrame::LIGHT) lights.push_back(i);
  }
  return views;
}

}  // namespace

std::string ViewSegmentationOptions::Check() const {
  if (std::string e = stack.Check(); !e.empty()) return "stack: " + e;
  if (mask_dilation < 0 || mask_dilation > 64) return "mask_dilation must be in 0..64";
  return "";
}

segmentation::Mask ObjectMask(const CameraView& view, int width, int height, int dilation) {
  segmentation::Mask seeds{width, height, std::vector<uint8_t>(static_cast<size_t>(width) * height, 0)};
  for (int j = 0; j < view.point_index_size(); ++j) {
    const double u = view.pixel(2 * j), v = view.pixel(2 * j + 1);
    if (!std::isfinite(u) || !std::isfinite(v)) continue;
    const int x0 = static_cast<int>(std::floor(u)), y0 = static_cast<int>(std::floor(v));
    for (int y = y0; y <= y0 + 1; ++y) {
      for (int x = x0; x <= x0 + 1; ++x) {
        if (x >= 0 && y >= 0 && x < width && y < height) seeds.inside[static_cast<size_t>(y) * width + x] = 1;
      }
    }
  }
  if (dilation == 0) return seeds;
  // Separable square dilation: rows, then columns.
  std::vector<uint8_t> rows(seeds.inside.size(), 0);
  for (int y = 0; y < height; ++y) {
    int last = -1 << 20;  // last seed at or left of x, then right reach
    const uint8_t* in = &seeds.inside[static_cast<size_t>(y) * width];
    uint8_t* out = &rows[static_cast<size_t>(y) * width];
    for (int x = 0; x < width; ++x) {
      if (in[x]) last = x;
      if (x - last <= dilation) out[x] = 1;
    }
    last = 1 << 20;
    for (int x = width - 1; x >= 0; --x) {
      if (in[x]) last = x;
      if (last - x <= dilation) out[x] = 1;
    }
  }
  segmentation::Mask mask{width, height, std::vector<uint8_t>(seeds.inside.size(), 0)};
  for (int x = 0; x < width; ++x) {
    int last = -1 << 20;
    for (int y = 0; y < height; ++y) {
      if (rows[static_cast<size_t>(y) * width + x]) last = y;
      if (y - last <= dilation) mask.inside[static_cast<size_t>(y) * width + x] = 1;
    }
    last = 1 << 20;
    for (int y = height - 1; y >= 0; --y) {
      if (rows[static_cast<size_t>(y) * width + x]) last = y;
      if (last - y <= dilation) mask.inside[static_cast<size_t>(y) * width + x] = 1;
    }
  }
  return mask;
}

segmentation::RgbImage ToRgb8(const image::Image& frame) {
  segmentation::RgbImage out;
  out.width = frame.width;
  out.height = frame.height;
  out.rgb.resize(frame.rgb.size());
  const int shift = frame.bit_depth == 16 ? 8 : 0;
  for (size_t i = 0; i < frame.rgb.size(); ++i) out.rgb[i] = static_cast<uint8_t>(frame.rgb[i] >> shift);
  return out;
}

ViewSegmentation SegmentView(const Dataset& dataset, int view_index, const std::vector<segmentation::RgbImage>& frames,
                             const ViewSegmentationOptions& options, ViewSegmentationImages* images) {
  if (view_index < 0 || view_index >= dataset.views_size()) {
    throw std::invalid_argument("view " + std::to_string(view_index) + ": the dataset has " +
                                std::to_string(dataset.views_size()) + " views");
  }
  return SegmentView(dataset.views(view_index), static_cast<uint32_t>(view_index),
                     static_cast<int>(dataset.calibration().camera().width()),
                     static_cast<int>(dataset.calibration().camera().height()), frames, options, images);
}

ViewSegmentation SegmentView(const CameraView& view, uint32_t view_index, int width, int height,
                             const std::vector<segmentation::RgbImage>& frames, const ViewSegmentationOptions& options,
                             ViewSegmentationImages* images) {
  const auto t0 = std::chrono::steady_clock::now();
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("view segmentation options: " + e);
  const std::string name = "view " + std::to_string(view_index);
  if (frames.empty()) throw std::invalid_argument(name + ": no light frames");
  if (view.pixel_size() != 2 * view.point_index_size()) {
    throw std::invalid_argument(name + ": pixel is not parallel to point_index");
  }
  for (const segmentation::RgbImage& f : frames) {
    if (f.width != width || f.height != height) {
      throw std::invalid_argument(name + ": a light frame is " + std::to_string(f.width) + "x" +
                                  std::to_string(f.height) + ", the calibration's camera " + std::to_string(width) +
                                  "x" + std::to_string(height));
    }
  }
  const segmentation::Mask mask = ObjectMask(view, width, height, options.mask_dilation);
  segmentation::StackSegmentation seg = segmentation::SegmentImageStack(frames, &mask, options.stack);
  if (!seg.ok()) throw std::invalid_argument(name + ": " + seg.message);

  ViewSegmentation out;
  out.set_view(view_index);
  out.set_width(static_cast<uint32_t>(width));
  out.set_height(static_cast<uint32_t>(height));
  out.set_num_segments(seg.num_regions());
  out.mutable_point_segment()->Reserve(view.point_index_size());
  for (int j = 0; j < view.point_index_size(); ++j) {
    const long x = std::lround(view.pixel(2 * j)), y = std::lround(view.pixel(2 * j + 1));
    uint32_t s = 0;
    if (x >= 0 && y >= 0 && x < width && y < height) s = seg.labels.labels[static_cast<size_t>(y) * width + x];
    out.add_point_segment(s);
  }
  // Mean linear colour per segment over its pixels and the stack.
  std::vector<double> sum(3 * static_cast<size_t>(seg.num_regions()), 0.0);
  for (const segmentation::RgbImage& f : frames) {
    for (size_t p = 0; p < seg.labels.labels.size(); ++p) {
      const uint32_t s = seg.labels.labels[p];
      if (s == 0) continue;
      for (int c = 0; c < 3; ++c) sum[3 * (s - 1) + c] += f.rgb[3 * p + c];
    }
  }
  for (uint32_t s = 0; s < seg.num_regions(); ++s) {
    out.add_segment_pixels(seg.sizes[s]);
    const double n = static_cast<double>(seg.sizes[s]) * frames.size() * 255.0;
    for (int c = 0; c < 3; ++c) out.add_segment_rgb(static_cast<float>(sum[3 * s + c] / n));
  }
  if (images) {
    images->labels = std::move(seg.labels);
    images->mean = segmentation::MeanImage(frames);
  }
  out.set_seconds(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  return out;
}

std::vector<segmentation::RgbImage> ReadViewLightFrames(const std::string& dir, const CaptureManifest& manifest,
                                                        int view) {
  const auto views = LightFramesByView(manifest);
  if (view < 0 || view >= static_cast<int>(views.size())) {
    throw std::runtime_error(dir + "/capture.txtpb: no view " + std::to_string(view) + " (the capture has " +
                             std::to_string(views.size()) + ")");
  }
  auto it = views.begin();
  std::advance(it, view);
  std::vector<segmentation::RgbImage> out;
  for (int i : it->second) {
    const CapturedFrame& f = manifest.frames(i);
    const std::string path = dir + "/" + f.file();
    std::string bytes;
    try {
      bytes = ReadFileToString(path);
    } catch (const MessageIoError& e) {
      throw std::runtime_error(std::string(e.what()) + " (a light frame of view " + std::to_string(view) + ")");
    }
    if (!f.sha256().empty() && Sha256Hex(bytes) != f.sha256()) {
      throw std::runtime_error(path + ": checksum does not match the manifest (altered or corrupt frame)");
    }
    try {
      out.push_back(ToRgb8(image::DecodePng(bytes, path)));
    } catch (const image::ImageError& e) {
      throw std::runtime_error(e.what());
    }
  }
  if (out.empty()) throw std::runtime_error(dir + "/capture.txtpb: view " + std::to_string(view) + " has no light frames");
  return out;
}

std::vector<std::string> ViewLightFrameFiles(const CaptureManifest& manifest, int view) {
  const auto views = LightFramesByView(manifest);
  if (view < 0 || view >= static_cast<int>(views.size())) return {};
  auto it = views.begin();
  std::advance(it, view);
  std::vector<std::string> files;
  for (int i : it->second) files.push_back(manifest.frames(i).file());
  return files;
}

void CheckDatasetMatchesCapture(const Dataset& d, const CaptureManifest& manifest) {
  const auto views = LightFramesByView(manifest);
  if (d.object() != manifest.object()) {
    throw std::invalid_argument("object is '" + d.object() + "', the capture's '" + manifest.object() + "'");
  }
  const Intrinsics& a = d.calibration().camera();
  const Intrinsics& b = manifest.calibration().camera();
  if (a.width() != b.width() || a.height() != b.height() || a.fx() != b.fx() || a.fy() != b.fy() ||
      a.cx() != b.cx() || a.cy() != b.cy()) {
    throw std::invalid_argument("calibration.camera differs from the capture's (another rig or calibration)");
  }
  if (d.calibration().lights_size() != manifest.calibration().lights_size()) {
    throw std::invalid_argument("calibration.lights differ from the capture's (another rig)");
  }
  if (static_cast<size_t>(d.views_size()) != views.size()) {
    throw std::invalid_argument("views: " + std::to_string(d.views_size()) + ", the capture has " +
                                std::to_string(views.size()));
  }
  int v = 0;
  for (const auto& [number, lights] : views) {
    const CameraView& view = d.views(v);
    if (static_cast<size_t>(view.light_positions_size()) != lights.size()) {
      throw std::invalid_argument("views[" + std::to_string(v) + "]: " + std::to_string(view.light_positions_size()) +
                                  " lights, the capture's view " + std::to_string(number) + " has " +
                                  std::to_string(lights.size()) + " light frames");
    }
    if (!lights.empty()) {
      double diff = std::fmod(std::abs(view.turntable_angle_deg() - manifest.frames(lights[0]).angle_deg()), 360.0);
      diff = std::min(diff, 360.0 - diff);
      if (diff > 0.5) {
        throw std::invalid_argument("views[" + std::to_string(v) + "].turntable_angle_deg is " +
                                    std::to_string(view.turntable_angle_deg()) + ", the capture's " +
                                    std::to_string(manifest.frames(lights[0]).angle_deg()));
      }
    }
    ++v;
  }
}

}  // namespace matscan::analysis
