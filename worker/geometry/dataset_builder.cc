#include "worker/geometry/dataset_builder.h"

#include <chrono>
#include <cmath>
#include <map>
#include <stdexcept>
#include <unordered_map>
#include <atomic>
#include <functional>
#include <memory>

#include "proto/message_io.h"
#include "storage/checksum.h"
#include "worker/geometry/parallel.h"

namespace matscan::geometry {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

Eigen::Vector3d ToEigen(const Vec3& v) { return {v.x(), v.y(), v.z()}; }
void SetVec3(const Eigen::Vector3d& e, Vec3* v) {
  v->set_x(e.x());
  v->set_y(e.y());
  v->set_z(e.z());
}

// Linear colour at a sub-pixel position (bilinear), in [0, 1].
void Sample(const image::Image& im, const Eigen::Vector2d& px, float* rgb) {
  const double x = std::clamp(px.x(), 0.0, im.width - 1.0), y = std::clamp(px.y(), 0.0, im.height - 1.0);
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  const int x1 = std::min(x0 + 1, im.width - 1), y1 = std::min(y0 + 1, im.height - 1);
  const double fx = x - x0, fy = y - y0;
  for (int c = 0; c < 3; ++c) {
    const double v = (1 - fx) * (1 - fy) * im.Linear(x0, y0, c) + fx * (1 - fy) * im.Linear(x1, y0, c) +
                     (1 - fx) * fy * im.Linear(x0, y1, c) + fx * fy * im.Linear(x1, y1, c);
    rgb[c] = static_cast<float>(v);
  }
}

struct ViewFrames {
  std::vector<int> patterns;  // frame index per gray-code image k
  int white = -1, dark = -1;
  std::vector<int> lights;    // frame indices of LIGHT frames
  double angle_sum = 0;
  int angle_count = 0;
};

// A manifest frame by index, decoded; throws std::runtime_error naming the
// file when it cannot be read. Called from several threads at once.
using FrameLoader = std::function<std::shared_ptr<const image::Image>(int)>;

Dataset BuildFromFrames(const CaptureManifest& manifest, const FrameLoader& load_frame,
                        const DatasetOptions& options, DatasetReport* report);

}  // namespace

std::string DatasetOptions::Check() const {
  if (!(min_height >= 0)) return "min_height must be >= 0";
  if (threads < 0) return "threads must be >= 0";
  if (outlier_neighbours < 0 || !(outlier_std_devs > 0)) return "outlier_neighbours must be >= 0 and outlier_std_devs > 0";
  for (const std::string& e : {decode.Check(), triangulation.Check(), fusion.Check(), surface.Check(),
                               visibility.Check()}) {
    if (!e.empty()) return e;
  }
  return "";
}

CaptureManifest ReadCaptureManifest(const std::string& dir) {
  CaptureManifest manifest;
  try {
    ReadMessage(dir + "/capture.txtpb", &manifest);
  } catch (const MessageIoError& e) {
    throw std::runtime_error(std::string("capture manifest: ") + e.what());
  }
  return manifest;
}

Dataset BuildDataset(const std::string& dir, const DatasetOptions& options, DatasetReport* report) {
  const CaptureManifest manifest = ReadCaptureManifest(dir);
  // Frames are read, verified and decoded as each view needs them, inside
  // the per-view workers: reading overlaps decoding, and only the views in
  // flight and the light frames are in memory, not the whole capture.
  std::atomic<int64_t> read_ns{0};
  const FrameLoader load = [&](int i) {
    const auto t = Clock::now();
    const CapturedFrame& f = manifest.frames(i);
    const std::string path = dir + "/" + f.file();
    std::string bytes;
    try {
      bytes = ReadFileToString(path);
    } catch (const MessageIoError& e) {
      throw std::runtime_error(e.what());
    }
    if (options.verify_checksums && !f.sha256().empty() && Sha256Hex(bytes) != f.sha256()) {
      throw std::runtime_error(path + ": checksum does not match the manifest (altered or corrupt frame)");
    }
    std::shared_ptr<const image::Image> im;
    try {
      im = std::make_shared<const image::Image>(image::DecodePng(bytes, path));
    } catch (const image::ImageError& e) {
      throw std::runtime_error(e.what());
    }
    read_ns += std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - t).count();
    return im;
  };
  Dataset d = BuildFromFrames(manifest, load, options, report);
  if (report) report->read_seconds = static_cast<double>(read_ns.load()) * 1e-9;
  return d;
}

Dataset BuildDatasetFromFrames(const CaptureManifest& manifest, const std::vector<image::Image>& frames,
                               const DatasetOptions& options, DatasetReport* report) {
  if (frames.size() != static_cast<size_t>(manifest.frames_size())) {
    throw std::invalid_argument("capture of '" + manifest.object() + "': frames and manifest differ in number");
  }
  return BuildFromFrames(
      manifest,
      [&](int i) { return std::shared_ptr<const image::Image>(std::shared_ptr<void>(), &frames[static_cast<size_t>(i)]); },
      options, report);
}

namespace {

Dataset BuildFromFrames(const CaptureManifest& manifest, const FrameLoader& load_frame,
                        const DatasetOptions& options, DatasetReport* report) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("dataset options: " + e);
  const auto t0 = Clock::now();
  const std::string what = "capture of '" + manifest.object() + "'";
  if (manifest.state() != CaptureManifest::COMPLETE) {
    throw std::runtime_error(what + " is not complete (" + CaptureManifest::State_Name(manifest.state()) +
                             (manifest.abort_reason().empty() ? "" : ": " + manifest.abort_reason()) + ")");
  }
  if (manifest.plan().mode() == LIGHT_SPIN || manifest.calibration().mode() == LIGHT_SPIN) {
    throw std::runtime_error(what + ": a light-spin capture has no 3D geometry (it is an image stack)");
  }
  const RigCalibration& cal = manifest.calibration();
  const PinholeDevice camera = PinholeDevice::FromCalibration(cal.camera(), cal.camera_pose(), "calibration camera");
  const PinholeDevice projector =
      PinholeDevice::FromCalibration(cal.projector(), cal.projector_pose(), "calibration projector");
  const Turntable turntable(cal);
  const int num_codes = GrayCodeImageCount(projector.width(), projector.height());
  // Pixel values scale with the exposure; the lights' intensities are
  // calibrated at the reference exposure.
  const double reference_ms = cal.reference_exposure_ms() > 0 ? cal.reference_exposure_ms() : 10.0;
  const double exposure_gain = manifest.plan().exposure_ms() > 0 ? manifest.plan().exposure_ms() / reference_ms : 1.0;
  const Eigen::Vector3d axis = ToEigen(cal.turntable_axis()).normalized();
  const Eigen::Vector3d center = ToEigen(cal.turntable_center());

  // A frame as the camera took it: loaded, and of the camera's size.
  auto load = [&](int i) {
    std::shared_ptr<const image::Image> im = load_frame(i);
    if (im->width != camera.width() || im->height != camera.height()) {
      throw std::runtime_error(what + ": frame " + manifest.frames(i).file() + " is " + std::to_string(im->width) +
                               "x" + std::to_string(im->height) + ", the camera " + std::to_string(camera.width()) +
                               "x" + std::to_string(camera.height()));
    }
    return im;
  };
  std::map<uint32_t, ViewFrames> views;
  for (int i = 0; i < manifest.frames_size(); ++i) {
    const CapturedFrame& f = manifest.frames(i);
    ViewFrames& v = views[f.view()];
    v.angle_sum += f.angle_deg();
    ++v.angle_count;
    if (f.kind() == CapturedFrame::LIGHT) {
      if (f.light() >= static_cast<uint32_t>(manifest.calibration().lights_size())) {
        throw std::runtime_error(what + ": frame " + f.file() + " uses light " + std::to_string(f.light()) +
                                 ", the calibration has " + std::to_string(manifest.calibration().lights_size()));
      }
      v.lights.push_back(i);
    } else if (f.kind() == CapturedFrame::PATTERN) {
      if (f.pattern() == 0) {
        v.dark = i;
      } else if (f.pattern() == 1) {
        v.white = i;
      } else {
        const uint32_t k = f.pattern() - 2;
        if (k >= static_cast<uint32_t>(num_codes)) {
          throw std::runtime_error(what + ": frame " + f.file() + " shows pattern " +
                                   std::to_string(f.pattern()) + ", beyond the projector's sequence");
        }
        if (v.patterns.size() <= k) v.patterns.resize(k + 1, -1);
        v.patterns[k] = i;
      }
    }
  }

  // Per view: decode, triangulate, into the object frame.
  std::vector<std::vector<Eigen::Vector3d>> object_points;
  std::vector<double> angles;
  std::vector<const ViewFrames*> view_frames;
  std::vector<std::vector<float>> measured_depth;
  std::vector<std::vector<std::shared_ptr<const image::Image>>> light_frames;
  DatasetReport local;
  DatasetReport& rep = report ? *report : local;
  rep = DatasetReport();
  // Per view, independently: decode, triangulate, the measured depth, into
  // the object frame. The views run in parallel, one per core.
  struct ViewResult {
    std::vector<Eigen::Vector3d> points;
    std::vector<float> measured;
    std::vector<std::shared_ptr<const image::Image>> lights;  // parallel to ViewFrames::lights
    DatasetReport::View report;
  };
  std::vector<std::pair<uint32_t, const ViewFrames*>> todo;
  for (const auto& [index, v] : views) {
    if (v.white < 0 || v.dark < 0 || static_cast<int>(v.patterns.size()) != num_codes ||
        std::count(v.patterns.begin(), v.patterns.end(), -1) > 0) {
      throw std::runtime_error(what + " view " + std::to_string(index) +
                               ": the gray-code sequence is incomplete (need dark, white and " +
                               std::to_string(num_codes) + " patterns)");
    }
    todo.emplace_back(index, &v);
  }
  auto process = [&](const ViewFrames& v) {
    ViewResult r;
    const double angle = v.angle_sum / v.angle_count;
    Correspondences c;
    {
      // The gray-code frames live only while this view decodes.
      std::vector<std::shared_ptr<const image::Image>> held;
      std::vector<const image::Image*> codes;
      for (int k : v.patterns) codes.push_back(held.emplace_back(load(k)).get());
      const auto white = load(v.white), dark = load(v.dark);
      c = DecodeGrayCode(codes, *white, *dark, projector.width(), projector.height(), options.decode);
    }
    for (int k : v.lights) r.lights.push_back(load(k));
    const std::vector<ViewPoint> points = Triangulate(c, camera, projector, options.triangulation);
    // What this view measured, per camera pixel: the depth of the point its
    // projector pixel triangulated to (visibility confirms against it).
    std::unordered_map<int32_t, float> depth_of;
    depth_of.reserve(points.size());
    for (const ViewPoint& p : points) {
      Eigen::Vector2d px;
      double z;
      if (camera.Project(p.position, &px, &z)) depth_of[p.projector_pixel] = static_cast<float>(z);
    }
    r.measured.assign(c.projector_pixel.size(), 0.0f);
    for (size_t k = 0; k < r.measured.size(); ++k) {
      const int32_t pp = c.projector_pixel[k];
      if (pp < 0) continue;
      auto it = depth_of.find(pp);
      if (it != depth_of.end()) r.measured[k] = it->second;
    }
    r.points.reserve(points.size());
    for (const ViewPoint& p : points) {
      const Eigen::Vector3d q = turntable.RigToObject(p.position, angle);
      if (options.min_height > 0 && (q - center).dot(axis) < options.min_height) continue;  // the table
      r.points.push_back(q);
    }
    r.report.angle_deg = angle;
    r.report.decoded_pixels = c.decoded();
    r.report.points = r.points.size();
    return r;
  };
  std::vector<ViewResult> results(todo.size());
  ParallelFor(todo.size(), [&](size_t i) { results[i] = process(*todo[i].second); }, options.threads);
  for (size_t i = 0; i < todo.size(); ++i) {
    rep.views.push_back(results[i].report);
    object_points.push_back(std::move(results[i].points));
    measured_depth.push_back(std::move(results[i].measured));
    light_frames.push_back(std::move(results[i].lights));
    angles.push_back(results[i].report.angle_deg);
    view_frames.push_back(todo[i].second);
  }
  rep.decode_seconds = Since(t0);

  const auto t1 = Clock::now();
  FusedCloud cloud = FusePoints(object_points, options.fusion);
  if (cloud.points.empty()) throw std::runtime_error(what + ": no 3D points (nothing decoded)");
  if (options.outlier_neighbours > 0) {
    const std::vector<bool> keep = InlierMask(cloud.points, options.outlier_neighbours, options.outlier_std_devs);
    FusedCloud kept;
    for (size_t i = 0; i < keep.size(); ++i) {
      if (!keep[i]) continue;
      kept.points.push_back(cloud.points[i]);
      kept.view.push_back(cloud.view[i]);
      kept.support.push_back(cloud.support[i]);
    }
    rep.outliers = cloud.points.size() - kept.points.size();
    cloud = std::move(kept);
  }
  // The camera in the object frame, once per view.
  std::vector<Eigen::Vector3d> eyes;
  for (double angle : angles) eyes.push_back(turntable.RigToObject(camera.center(), angle));
  std::vector<Eigen::Vector3d> viewpoints(cloud.points.size());
  for (size_t i = 0; i < cloud.points.size(); ++i) viewpoints[i] = eyes[cloud.view[i]];
  SurfaceOptions surface_options = options.surface;
  if (surface_options.threads == 0) surface_options.threads = options.threads;
  const Surface surface = EstimateSurface(cloud.points, viewpoints, options.fusion.voxel_size, surface_options);
  rep.fused_points = cloud.points.size();
  rep.triangles = surface.triangles.size();
  rep.surface_seconds = Since(t1);

  Dataset out;
  out.set_object(manifest.object());
  *out.mutable_calibration() = cal;
  out.mutable_points()->Reserve(3 * cloud.points.size());
  out.mutable_normals()->Reserve(3 * cloud.points.size());
  for (size_t i = 0; i < cloud.points.size(); ++i) {
    for (int k = 0; k < 3; ++k) {
      out.add_points(static_cast<float>(cloud.points[i][k]));
      out.add_normals(static_cast<float>(surface.normals[i][k]));
    }
  }
  for (const auto& t : surface.triangles) {
    for (uint32_t k : t) out.add_triangles(k);
  }

  const auto t2 = Clock::now();
  for (size_t vi = 0; vi < angles.size(); ++vi) {
    const double angle = angles[vi];
    const ViewMapping mapping = VisiblePoints(cloud.points, surface.normals, surface.triangles, camera,
                                              turntable, angle, options.visibility, &measured_depth[vi]);
    CameraView* view = out.add_views();
    view->set_turntable_angle_deg(angle);
    SetVec3(eyes[vi], view->mutable_camera_position());
    view->mutable_point_index()->Reserve(static_cast<int>(mapping.point_index.size()));
    for (size_t j = 0; j < mapping.point_index.size(); ++j) {
      view->add_point_index(mapping.point_index[j]);
      view->add_pixel(static_cast<float>(mapping.pixel[j].x()));
      view->add_pixel(static_cast<float>(mapping.pixel[j].y()));
    }
    for (size_t li = 0; li < view_frames[vi]->lights.size(); ++li) {
      const int fi = view_frames[vi]->lights[li];
      const image::Image& frame = *light_frames[vi][li];
      const CapturedFrame& f = manifest.frames(fi);
      const LightSource& light = cal.lights(static_cast<int>(f.light()));
      SetVec3(turntable.RigToObject(ToEigen(light.position()), angle), view->add_light_positions());
      view->add_light_intensities(exposure_gain * light.intensity() * f.level() / 1000.0);
      ColorObservations* colors = view->add_color_observations();
      colors->mutable_rgb()->Resize(static_cast<int>(3 * mapping.pixel.size()), 0.0f);
      float* rgb = colors->mutable_rgb()->mutable_data();
      for (size_t j = 0; j < mapping.pixel.size(); ++j) Sample(frame, mapping.pixel[j], rgb + 3 * j);
    }
    rep.views[vi].visible = mapping.point_index.size();
  }
  rep.visibility_seconds = Since(t2);
  rep.total_seconds = Since(t0);
  return out;
}

}  // namespace

}  // namespace matscan::geometry
