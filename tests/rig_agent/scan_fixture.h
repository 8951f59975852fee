#pragma once
// A whole scan of a library scene, end to end with the real programs -
// matscan-rig-sim, matscan-rig-agent, matscan dataset - and its geometry
// measured against the renderer's ground truth of every view. Shared by the
// scan tests and the scan benchmark. Needs MATSCAN_RIG_SIM_PATH,
// MATSCAN_RIG_AGENT_PATH, MATSCAN_CLI_PATH and MATSCAN_SOURCE_DIR defined.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "proto/message_io.h"
#include "rig_agent/sim/render.h"
#include "rig_agent/sim/scene.h"
#include "tests/child_process.h"
#include "tests/rig_sim/sim_process.h"
#include "worker/geometry/camera_model.h"
#include "worker/geometry/dataset_builder.h"

namespace matscan::testing {

struct ScanQuality {
  double rms_depth = 0;        // metres, point depth vs the true surface's along the camera ray
  double object_size = 0;      // metres, the object's largest extent (from the points)
  double mean_normal_error = 0;  // degrees
  size_t mappings = 0, occluded = 0;
  double coverage = 0;         // of the object's visible pixels, the share with a mapped point
  std::vector<double> errors;  // |depth error| of every measured mapping
  std::vector<double> normal_errors;  // degrees, of every measured mapping
  std::map<std::string, size_t> bad_normals;  // part -> mappings with a normal off by > 30 degrees
  double Percentile(double p) const {
    if (errors.empty()) return 0;
    std::vector<double> e = errors;
    std::nth_element(e.begin(), e.begin() + static_cast<long>(p * (e.size() - 1)), e.end());
    return e[static_cast<size_t>(p * (e.size() - 1))];
  }
};

// Called for every measured mapping (a point on the true surface): the view's
// index and ground truth, the pixel, the point, its normal error in degrees.
using MappingHook = std::function<void(size_t view, const GroundTruthMaps& truth, size_t pixel, uint32_t point,
                                       double normal_error_deg)>;

inline ScanQuality Evaluate(const Dataset& d, const std::string& scene_path, int width, int height,
                            const MappingHook& hook = nullptr);

// Captures `scene` (a copy, noise-free unless `noise_free` is false: then
// with the scene's sensor noise) at `size` into dir/capture with the
// real simulator and agent; returns the path of the scene copy (dir/scene.txtpb)
// the ground truth comes from. Throws std::runtime_error (with the programs'
// output) when a program fails.
inline std::string Capture(const std::string& scene_name, int width, int height, const std::string& dir,
                           bool one_light, bool noise_free = true) {
  const std::string source = std::string(MATSCAN_SOURCE_DIR) + "/rig_agent/sim/scenes/";
  // The scene, noise-free, its calibration file found from the copy.
  // A library scene by name, or any scene by absolute path (its
  // calibration_file still found in the library).
  std::string text = ReadFileToString(scene_name[0] == '/' ? scene_name : source + scene_name);
  const size_t cal = text.find("calibration_file: \"");
  if (cal != std::string::npos) text.insert(cal + 19, source);
  if (noise_free) text += "\nsensor { noise_free: true }\n";
  const std::string scene_path = dir + "/scene.txtpb";
  std::ofstream(scene_path) << text;
  const std::string size = std::to_string(width) + "x" + std::to_string(height);
  SimProcess sim({"--scene", scene_path, "--size", size, "--time-scale", "0.02", "--write-calibration",
                           dir + "/cal.txtpb"});
  // A plan of comments only is the default plan (every light); an empty
  // file is refused as empty.
  std::ofstream(dir + "/plan.txtpb") << (one_light ? "lights { light: 2 level: 1000 }\n" : "# the default plan\n");
  const std::string log = dir + "/log.txt";
  const std::string rig = sim.modbus_host() + ":" + std::to_string(sim.modbus_port());
  if (RunToExit({MATSCAN_RIG_AGENT_PATH, "--rig", rig, "--camera", sim.camera(), "--plan", dir + "/plan.txtpb",
           "--calibration", dir + "/cal.txtpb", "--object", "thing", "--out", dir + "/capture", "--spool",
           dir + "/spool"},
          log) != 0) {
    throw std::runtime_error("the capture of " + scene_name + " failed: " + ReadFileToString(log));
  }
  sim.Stop();
  return scene_path;
}

// Captures `scene` as Capture does, turns it into the Dataset with matscan
// dataset and measures its geometry against the ground truth of every view.
inline ScanQuality Scan(const std::string& scene_name, int width, int height, const std::string& dir, bool one_light) {
  const std::string scene_path = Capture(scene_name, width, height, dir, one_light);
  const std::string log = dir + "/log.txt";
  if (RunToExit({MATSCAN_CLI_PATH, "dataset", "--capture", dir + "/capture", "--out", dir + "/dataset.pb"}, log) != 0) {
    throw std::runtime_error("the Dataset of " + scene_name + " failed: " + ReadFileToString(log));
  }
  Dataset d;
  ReadMessage(dir + "/dataset.pb", &d);
  return Evaluate(d, scene_path, width, height);
}

// The geometry of a Dataset against the ground truth of the (resolved) scene
// it was captured from, at the capture's size.
inline ScanQuality Evaluate(const Dataset& d, const std::string& scene_path, int width, int height,
                            const MappingHook& hook) {
  // Ground truth of every view, from the renderer itself.
  const Scene resolved = LoadScene(scene_path, static_cast<uint32_t>(width), static_cast<uint32_t>(height));
  Renderer renderer(resolved);
  const geometry::PinholeDevice camera =
      geometry::PinholeDevice::FromCalibration(d.calibration().camera(), d.calibration().camera_pose(), "camera");
  const geometry::Turntable table(d.calibration());
  // Which parts are the object (not the rig's fixtures).
  std::vector<bool> object_part;
  const std::vector<std::string> part_names = renderer.PartNames();
  for (const std::string& name : part_names) {
    const std::string object = name.substr(0, name.find('/'));
    bool fixture = false;
    for (const SceneObject& o : resolved.objects()) fixture |= o.name() == object && o.fixture();
    object_part.push_back(!fixture);
  }

  ScanQuality q;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e9), hi = Eigen::Vector3d::Constant(-1e9);
  for (int i = 0; i + 2 < d.points_size(); i += 3) {
    const Eigen::Vector3d p(d.points(i), d.points(i + 1), d.points(i + 2));
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  q.object_size = (hi - lo).maxCoeff();
  double sq = 0, angle_sum = 0;
  size_t object_pixels = 0, covered_pixels = 0;
  for (int vi = 0; vi < d.views_size(); ++vi) {
    const CameraView& view = d.views(vi);
    RigView rv;
    rv.table_angle_deg = view.turntable_angle_deg();
    rv.noise_free = true;
    const Frame truth = renderer.Render(rv, true);
    const GroundTruthMaps& gt = truth.truth;
    std::vector<char> mapped(static_cast<size_t>(width) * height, 0);
    for (int j = 0; j < view.point_index_size(); ++j) {
      const uint32_t i = view.point_index(j);
      const Eigen::Vector3d p(d.points(3 * i), d.points(3 * i + 1), d.points(3 * i + 2));
      const Eigen::Vector3d n(d.normals(3 * i), d.normals(3 * i + 1), d.normals(3 * i + 2));
      Eigen::Vector2d px;
      double depth;
      if (!camera.Project(table.ObjectToRig(p, rv.table_angle_deg), &px, &depth)) continue;
      const int x = static_cast<int>(std::lround(px.x())), y = static_cast<int>(std::lround(px.y()));
      if (x < 0 || y < 0 || x >= width || y >= height) continue;
      const size_t k = static_cast<size_t>(y) * width + x;
      // Behind the true surface by more than this is hidden: 5 mm, or four
      // camera pixels' footprint at a coarse size (the depth measurement's
      // own resolution).
      const double hidden = std::max(0.005, 4 * camera.pixel_angle() * depth);
      mapped[k] = 1;
      ++q.mappings;
      // The true depth at the point's sub-pixel position: bilinear between
      // the four pixel centres around it, all on the same surface.
      const int x0 = static_cast<int>(std::floor(px.x())), y0 = static_cast<int>(std::floor(px.y()));
      if (x0 < 0 || y0 < 0 || x0 + 1 >= width || y0 + 1 >= height) continue;
      const double fx = px.x() - x0, fy = px.y() - y0;
      const double d00 = gt.depth[y0 * width + x0], d10 = gt.depth[y0 * width + x0 + 1];
      const double d01 = gt.depth[(y0 + 1) * width + x0], d11 = gt.depth[(y0 + 1) * width + x0 + 1];
      if (d00 <= 0 || d10 <= 0 || d01 <= 0 || d11 <= 0) continue;  // at the silhouette
      if (std::max({d00, d10, d01, d11}) - std::min({d00, d10, d01, d11}) > 0.01) {
        // A depth edge between the pixel centres: judge by the nearest one.
        if (gt.depth[k] > 0 && depth - gt.depth[k] > hidden) ++q.occluded;
        continue;
      }
      const double true_depth = (1 - fx) * (1 - fy) * d00 + fx * (1 - fy) * d10 + (1 - fx) * fy * d01 + fx * fy * d11;
      if (depth - true_depth > hidden) {
        ++q.occluded;  // something nearer stands in front of it
        continue;
      }
      sq += (depth - true_depth) * (depth - true_depth);
      q.errors.push_back(std::abs(depth - true_depth));
      const Eigen::Vector3d true_normal(gt.normal[3 * k], gt.normal[3 * k + 1], gt.normal[3 * k + 2]);
      const Eigen::Vector3d rig_normal = table.RotateToRig(n, rv.table_angle_deg);
      const double angle = std::acos(std::clamp(rig_normal.normalized().dot(true_normal), -1.0, 1.0)) * 180 / M_PI;
      angle_sum += angle;
      q.normal_errors.push_back(angle);
      if (hook) hook(static_cast<size_t>(vi), gt, k, i, angle);
      if (angle > 30 && gt.part_id[k] > 0) ++q.bad_normals[part_names[gt.part_id[k] - 1]];
    }
    // Coverage of the object's visible pixels (within a pixel of a mapped point).
    for (int y = 1; y + 1 < height; ++y) {
      for (int x = 1; x + 1 < width; ++x) {
        const size_t k = static_cast<size_t>(y) * width + x;
        const uint16_t part = gt.part_id[k];
        if (part == 0 || !object_part[part - 1]) continue;
        ++object_pixels;
        bool near = false;
        for (int dy = -1; dy <= 1 && !near; ++dy) {
          for (int dx = -1; dx <= 1 && !near; ++dx) near = mapped[k + dy * width + dx];
        }
        covered_pixels += near;
      }
    }
  }
  const size_t measured = q.mappings - q.occluded;
  q.rms_depth = measured ? std::sqrt(sq / measured) : 0;
  q.mean_normal_error = measured ? angle_sum / measured : 0;
  q.coverage = object_pixels ? static_cast<double>(covered_pixels) / object_pixels : 0;
  return q;
}

}  // namespace matscan::testing
