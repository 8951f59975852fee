// Geometry of a turntable scan against an analytic world: a sphere on the
// table, seen by a pinhole camera and lit by a pinhole projector casting
// OpenCV's gray code, rendered in closed form here (the simulated rig renders
// the real scenes).

#include <gtest/gtest.h>

#include <opencv2/structured_light.hpp>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <thread>

#include <unistd.h>

#include "proto/message_io.h"
#include "storage/checksum.h"
#include "worker/geometry/dataset_builder.h"
#include "worker/geometry/parallel.h"
#include "worker/geometry/dataset_views.h"

namespace matscan::geometry {
namespace {

constexpr double kPi = 3.14159265358979323846;

void SetVec3(Vec3* v, double x, double y, double z) {
  v->set_x(x);
  v->set_y(y);
  v->set_z(z);
}

// A pose looking from `eye` at `target`, y down in the image.
Pose LookAt(Eigen::Vector3d eye, Eigen::Vector3d target) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d(0, 0, 1)).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Pose p;
  Eigen::Matrix3d r;
  r.col(0) = x;
  r.col(1) = y;
  r.col(2) = z;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) p.add_rotation(r(i, j));
  }
  SetVec3(p.mutable_translation(), eye.x(), eye.y(), eye.z());
  return p;
}

struct World {
  RigCalibration calibration;
  Eigen::Vector3d sphere_center{0.01, 0.005, 0.06};  // object frame, off the axis
  double radius = 0.05;

  World() {
    Intrinsics* cam = calibration.mutable_camera();
    cam->set_width(320);
    cam->set_height(240);
    cam->set_fx(600);
    cam->set_fy(600);
    cam->set_cx(159.5);
    cam->set_cy(119.5);
    *calibration.mutable_camera_pose() = LookAt({0, -0.6, 0.25}, {0, 0, 0.06});
    Intrinsics* proj = calibration.mutable_projector();
    proj->set_width(256);
    proj->set_height(128);
    proj->set_fx(420);
    proj->set_fy(420);
    proj->set_cx(127.5);
    proj->set_cy(63.5);
    *calibration.mutable_projector_pose() = LookAt({0.18, -0.55, 0.3}, {0, 0, 0.06});
    LightSource* light = calibration.add_lights();
    SetVec3(light->mutable_position(), -0.4, -0.4, 0.5);
    light->set_intensity(1.0);
    SetVec3(calibration.mutable_turntable_axis(), 0, 0, 1);
    SetVec3(calibration.mutable_turntable_center(), 0, 0, 0);
  }

  // First hit of a rig-frame ray with the sphere at table angle `a`.
  bool Hit(const Turntable& t, double a, const Eigen::Vector3d& o, const Eigen::Vector3d& d, Eigen::Vector3d* p) const {
    const Eigen::Vector3d c = t.ObjectToRig(sphere_center, a);
    const Eigen::Vector3d oc = o - c;
    const double b = oc.dot(d), cc = oc.squaredNorm() - radius * radius;
    const double disc = b * b - cc;
    if (disc < 0) return false;
    const double s = -b - std::sqrt(disc);
    if (s <= 0) return false;
    *p = o + s * d;
    return true;
  }
};

// The frames of one view: dark, white, every gray-code image, one light.
CaptureManifest Capture(const World& w, std::vector<image::Image>* frames) {
  CaptureManifest m;
  m.set_object("sphere");
  m.set_state(CaptureManifest::COMPLETE);
  *m.mutable_calibration() = w.calibration;
  const PinholeDevice cam = PinholeDevice::FromCalibration(w.calibration.camera(), w.calibration.camera_pose(), "camera");
  const PinholeDevice proj = PinholeDevice::FromCalibration(w.calibration.projector(), w.calibration.projector_pose(), "projector");
  const Turntable table(w.calibration);
  cv::structured_light::GrayCodePattern::Params params;
  params.width = proj.width();
  params.height = proj.height();
  auto gray = cv::structured_light::GrayCodePattern::create(params);
  std::vector<cv::Mat> codes;
  gray->generate(codes);
  for (int view = 0; view < 8; ++view) {
    const double angle = 45.0 * view;
    // Per camera pixel: the projector pixel lighting it (or none) and the shade.
    std::vector<cv::Point> lit(cam.width() * cam.height(), cv::Point(-1, -1));
    std::vector<double> shade(cam.width() * cam.height(), 0);
    const Eigen::Vector3d light_pos(-0.4, -0.4, 0.5);
    for (int y = 0; y < cam.height(); ++y) {
      for (int x = 0; x < cam.width(); ++x) {
        Eigen::Vector3d p;
        if (!w.Hit(table, angle, cam.center(), cam.Ray({x, y}), &p)) continue;
        const Eigen::Vector3d n = (p - table.ObjectToRig(w.sphere_center, angle)).normalized();
        shade[y * cam.width() + x] = 0.8 * std::max(0.0, n.dot((light_pos - p).normalized()));
        Eigen::Vector2d pp;
        double depth;
        if (!proj.Project(p, &pp, &depth)) continue;
        Eigen::Vector3d back;
        // Shadow: the projector must see this point first.
        if (!w.Hit(table, angle, proj.center(), (p - proj.center()).normalized(), &back) || (back - p).norm() > 1e-6) continue;
        const int px = static_cast<int>(std::lround(pp.x())), py = static_cast<int>(std::lround(pp.y()));
        if (px < 0 || py < 0 || px >= proj.width() || py >= proj.height()) continue;
        lit[y * cam.width() + x] = {px, py};
      }
    }
    auto frame = [&](CapturedFrame::Kind kind, int pattern, auto value) {
      image::Image im;
      im.width = cam.width();
      im.height = cam.height();
      im.bit_depth = 8;
      im.rgb.resize(im.pixels() * 3);
      for (int i = 0; i < cam.width() * cam.height(); ++i) {
        const uint16_t v = static_cast<uint16_t>(std::clamp(value(i), 0.0, 255.0));
        im.rgb[3 * i] = im.rgb[3 * i + 1] = im.rgb[3 * i + 2] = v;
      }
      frames->push_back(std::move(im));
      CapturedFrame* f = m.add_frames();
      f->set_view(view);
      f->set_angle_deg(angle);
      f->set_kind(kind);
      f->set_pattern(pattern);
      f->set_level(1000);
      f->set_file("v" + std::to_string(view) + "_" + std::to_string(frames->size()) + ".png");
    };
    frame(CapturedFrame::PATTERN, 0, [&](int) { return 10.0; });
    frame(CapturedFrame::PATTERN, 1, [&](int i) { return lit[i].x >= 0 ? 230.0 : 10.0; });
    for (size_t k = 0; k < codes.size(); ++k) {
      frame(CapturedFrame::PATTERN, static_cast<int>(2 + k), [&](int i) {
        if (lit[i].x < 0) return 10.0;
        return codes[k].at<uint8_t>(lit[i].y, lit[i].x) ? 230.0 : 10.0;
      });
    }
    frame(CapturedFrame::LIGHT, 0, [&](int i) { return 255.0 * shade[i]; });
  }
  return m;
}

TEST(Camera, ProjectsAndUnprojectsConsistentlyWithDistortion) {
  World w;
  Intrinsics k = w.calibration.camera();
  for (double d : {-0.12, 0.05, 0.001, -0.002, 0.01}) k.add_distortion(d);
  const PinholeDevice cam = PinholeDevice::FromCalibration(k, w.calibration.camera_pose(), "camera");
  for (double u : {10.0, 160.0, 300.5}) {
    for (double v : {5.0, 119.5, 230.0}) {
      const Eigen::Vector3d p = cam.center() + 0.7 * cam.Ray({u, v});
      Eigen::Vector2d px;
      double depth;
      ASSERT_TRUE(cam.Project(p, &px, &depth));
      EXPECT_NEAR(px.x(), u, 1e-6);
      EXPECT_NEAR(px.y(), v, 1e-6);
    }
  }
  Intrinsics bad = k;
  bad.set_fx(0);
  EXPECT_THROW(PinholeDevice::FromCalibration(bad, w.calibration.camera_pose(), "camera"), std::invalid_argument);
  Pose skew = w.calibration.camera_pose();
  skew.set_rotation(0, 2.0);
  EXPECT_THROW(PinholeDevice::FromCalibration(k, skew, "camera"), std::invalid_argument);
}

TEST(Turntable, TurnsCounterClockwiseAboutItsAxis) {
  World w;
  const Turntable t(w.calibration);
  const Eigen::Vector3d p = t.ObjectToRig({1, 0, 0.5}, 90);
  EXPECT_NEAR(p.x(), 0, 1e-12);
  EXPECT_NEAR(p.y(), 1, 1e-12);
  EXPECT_NEAR(p.z(), 0.5, 1e-12);
  const Eigen::Vector3d back = t.RigToObject(p, 90);
  EXPECT_NEAR(back.x(), 1, 1e-12);
}

// The test world's capture turned into a Dataset (2 mm voxels).
Dataset SphereDataset(const World& w, DatasetReport* report = nullptr) {
  std::vector<image::Image> frames;
  const CaptureManifest m = Capture(w, &frames);
  DatasetOptions options;
  options.fusion.voxel_size = 0.002;
  return BuildDatasetFromFrames(m, frames, options, report);
}

TEST(Dataset, SphereGeometryMatchesTheTruth) {
  World w;
  DatasetReport report;
  const Dataset d = SphereDataset(w, &report);
  ASSERT_EQ(d.views_size(), 8);
  const size_t n = d.points_size() / 3;
  ASSERT_GT(n, 1000u);
  ASSERT_EQ(d.normals_size(), d.points_size());
  EXPECT_GT(d.triangles_size(), 3 * static_cast<int>(n));  // about two triangles per point
  double sq = 0, angle_sum = 0;
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d p(d.points(3 * i), d.points(3 * i + 1), d.points(3 * i + 2));
    const Eigen::Vector3d nn(d.normals(3 * i), d.normals(3 * i + 1), d.normals(3 * i + 2));
    const double r = (p - w.sphere_center).norm() - w.radius;
    sq += r * r;
    const Eigen::Vector3d truth = (p - w.sphere_center).normalized();
    angle_sum += std::acos(std::clamp(nn.normalized().dot(truth), -1.0, 1.0)) * 180 / kPi;
  }
  const double rms = std::sqrt(sq / n);
  // 0.18 mm and 1.0 degree (0.39 mm and 1.5 degrees with each projector
  // pixel's own camera centroid, subpixel_window 0).
  EXPECT_LT(rms, 0.0025 * 2 * w.radius) << "RMS point-to-surface error " << rms;
  EXPECT_LT(angle_sum / n, 1.5) << "mean normal error in degrees";
  // Coverage: the fused points cover the sphere's upper, seen part densely.
  int bins_hit = 0, bins = 0;
  for (int t = 0; t < 6; ++t) {      // polar bands 0..~60 degrees from the top
    for (int a = 0; a < 12; ++a) {   // 30-degree azimuth sectors
      ++bins;
      for (size_t i = 0; i < n; ++i) {
        const Eigen::Vector3d q = (Eigen::Vector3d(d.points(3 * i), d.points(3 * i + 1), d.points(3 * i + 2)) - w.sphere_center).normalized();
        const double polar = std::acos(q.z()) * 180 / kPi, az = std::atan2(q.y(), q.x()) * 180 / kPi + 180;
        if (polar >= 10 * t && polar < 10 * (t + 1) && az >= 30 * a && az < 30 * (a + 1)) {
          ++bins_hit;
          break;
        }
      }
    }
  }
  EXPECT_GE(bins_hit, bins * 9 / 10);
}

TEST(Dataset, MapsOnlyVisiblePointsWithTheirColours) {
  World w;
  const Dataset d = SphereDataset(w);
  const PinholeDevice cam = PinholeDevice::FromCalibration(w.calibration.camera(), w.calibration.camera_pose(), "camera");
  const Turntable table(w.calibration);
  int colours = 0, off = 0;
  for (const CameraView& v : d.views()) {
    ASSERT_GT(v.point_index_size(), 100);
    ASSERT_EQ(v.pixel_size(), 2 * v.point_index_size());
    ASSERT_EQ(v.light_positions_size(), 1);
    ASSERT_EQ(v.color_observations_size(), 1);
    ASSERT_EQ(v.color_observations(0).rgb_size(), 3 * v.point_index_size());
    const Eigen::Vector3d eye(v.camera_position().x(), v.camera_position().y(), v.camera_position().z());
    for (int j = 0; j < v.point_index_size(); ++j) {
      const uint32_t i = v.point_index(j);
      const Eigen::Vector3d p(d.points(3 * i), d.points(3 * i + 1), d.points(3 * i + 2));
      // No occluded point: on a sphere, visible means its true normal faces the camera.
      EXPECT_GT((p - w.sphere_center).normalized().dot((eye - p).normalized()), -0.05);
      // The pixel is where the camera sees the point.
      Eigen::Vector2d px;
      double depth;
      ASSERT_TRUE(cam.Project(table.ObjectToRig(p, v.turntable_angle_deg()), &px, &depth));
      EXPECT_NEAR(px.x(), v.pixel(2 * j), 0.01);
      EXPECT_NEAR(px.y(), v.pixel(2 * j + 1), 0.01);
      // The colour is the point's shade under the light (Lambertian 0.8).
      const Eigen::Vector3d lp(v.light_positions(0).x(), v.light_positions(0).y(), v.light_positions(0).z());
      const double expected = 0.8 * std::max(0.0, (p - w.sphere_center).normalized().dot((lp - p).normalized()));
      ++colours;
      off += std::abs(v.color_observations(0).rgb(3 * j) - expected) > 0.06;
    }
  }
  // Bilinear samples straddling the silhouette may mix in the background:
  // allow a few in a thousand.
  EXPECT_LT(off, colours / 200) << off << " of " << colours << " colours off by more than 0.06";
}

// The measured-depth rule of VisiblePoints: of the four pixels a point's
// colours are sampled from, three must have measured its depth, the nearest
// among them (a plane facing the camera, splatted densely enough that the
// mesh's depth test passes everywhere; one point under test at (160.3, 120.4)).
TEST(Visibility, TheNearestOfThreeMeasuredPixelsMustBeOneOfThem) {
  World w;
  const PinholeDevice cam = PinholeDevice::FromCalibration(w.calibration.camera(), w.calibration.camera_pose(), "camera");
  const Turntable table(w.calibration);
  const double depth = 0.6;
  auto at = [&](double u, double v) {
    const Eigen::Vector3d ray = cam.Ray({u, v});
    return Eigen::Vector3d(cam.center() + depth / ray.dot(cam.axis()) * ray);
  };
  std::vector<Eigen::Vector3d> points = {at(160.3, 120.4)};
  for (double v = 115; v <= 126; v += 0.25) {
    for (double u = 155; u <= 166; u += 0.25) points.push_back(at(u, v));
  }
  const std::vector<Eigen::Vector3d> normals(points.size(), -cam.axis());
  auto mapped = [&](std::vector<std::pair<int, int>> unmeasured) {
    std::vector<float> measured(static_cast<size_t>(cam.width()) * cam.height(), static_cast<float>(depth));
    for (auto [x, y] : unmeasured) measured[static_cast<size_t>(y) * cam.width() + x] = 0;
    const ViewMapping m = VisiblePoints(points, normals, {}, cam, table, 0, VisibilityOptions{}, &measured);
    return !m.point_index.empty() && m.point_index[0] == 0;
  };
  EXPECT_TRUE(mapped({}));
  EXPECT_TRUE(mapped({{161, 121}}));              // one far pixel unmeasured: three agree
  EXPECT_FALSE(mapped({{160, 120}}));             // the nearest unmeasured
  EXPECT_FALSE(mapped({{161, 120}, {160, 121}}));  // two unmeasured
  EXPECT_TRUE(mapped({{162, 120}, {159, 119}}));   // outside its four pixels
}

// Every test below holds in every interleaving of the threads: none counts on
// a thread being scheduled within some time (a count of calls after a failure
// is not bounded by anything ParallelFor controls while the failing thread is
// descheduled between its throw and its catch).

// Counts the calls in progress: ParallelFor must not return while one runs.
struct InFlight {
  explicit InFlight(std::atomic<int>& n) : n_(n) { ++n_; }
  ~InFlight() { --n_; }
  std::atomic<int>& n_;
};

TEST(ParallelFor, RunsEveryItemOnceAndReturnsAfterTheLastCall) {
  for (size_t chunk : {1, 7, 1000, 5000}) {
    std::vector<std::atomic<int>> hits(1000);
    std::atomic<int> in_flight{0};
    ParallelFor(
        hits.size(),
        [&](size_t i) {
          InFlight guard(in_flight);
          ++hits[i];
        },
        2, chunk);
    for (const auto& h : hits) EXPECT_EQ(h.load(), 1) << "chunk " << chunk;
    EXPECT_EQ(in_flight.load(), 0) << "chunk " << chunk;
  }
}

TEST(ParallelFor, OneThreadStopsAtTheFailingCall) {
  // One worker: the calls are in order, so exactly items 0..10 run, also with
  // a chunk that goes past the failing item (its rest is skipped).
  for (size_t chunk : {1, 7}) {
    std::vector<size_t> ran;
    try {
      ParallelFor(
          100,
          [&](size_t i) {
            ran.push_back(i);
            if (i == 10) throw std::runtime_error("item 10");
          },
          1, chunk);
      ADD_FAILURE() << "no exception, chunk " << chunk;
    } catch (const std::runtime_error& e) {
      EXPECT_STREQ(e.what(), "item 10");
    }
    std::vector<size_t> expected(11);
    std::iota(expected.begin(), expected.end(), 0);
    EXPECT_EQ(ran, expected) << "chunk " << chunk;
  }
}

// What ParallelFor promises across threads: once a call has thrown and its
// thread has recorded the failure, no other thread starts another chunk; the
// chunk a thread already holds is finished. To make "once recorded" a fact
// rather than a guess about scheduling, the pool thread's first call throws,
// and every call of the calling thread waits, first until that throw, then
// until the pool thread has exited (a thread_local's destructor says so):
// the failure was recorded before that. So in every interleaving the pool
// thread makes exactly one call and the calling thread exactly the calls of
// the one chunk it holds, or none (when the pool thread threw and exited
// before the calling thread took its first chunk). Without the stop, the
// calling thread would run every other item.
TEST(ParallelFor, AFailureStopsTheOtherThreadAfterItsCurrentChunk) {
  struct ExitSignal {
    std::atomic<bool>* flag = nullptr;
    ~ExitSignal() {
      if (flag) flag->store(true);
    }
  };
  const auto hang_guard = std::chrono::seconds(120);  // only against a hang; never the assertion
  for (size_t chunk : {1, 7}) {
    const std::thread::id caller = std::this_thread::get_id();
    std::atomic<bool> thrown{false}, pool_exited{false}, timed_out{false};
    std::atomic<size_t> caller_calls{0}, pool_calls{0};
    std::atomic<int> in_flight{0};
    const auto deadline = std::chrono::steady_clock::now() + hang_guard;
    auto wait_for = [&](const std::atomic<bool>& flag) {
      while (!flag.load()) {
        if (std::chrono::steady_clock::now() > deadline) {
          timed_out = true;
          return;
        }
        std::this_thread::yield();
      }
    };
    EXPECT_THROW(ParallelFor(
                     100000,
                     [&](size_t) {
                       InFlight guard(in_flight);
                       if (std::this_thread::get_id() != caller) {
                         ++pool_calls;
                         thread_local ExitSignal on_exit;
                         on_exit.flag = &pool_exited;
                         thrown = true;
                         throw std::runtime_error("pool thread");
                       }
                       ++caller_calls;
                       wait_for(thrown);
                       wait_for(pool_exited);
                     },
                     2, chunk),
                 std::runtime_error);
    ASSERT_FALSE(timed_out) << "chunk " << chunk << ": the pool thread never threw or never exited";
    EXPECT_EQ(pool_calls.load(), 1u) << "chunk " << chunk;
    EXPECT_TRUE(caller_calls.load() == 0 || caller_calls.load() == chunk)
        << "chunk " << chunk << ": " << caller_calls.load() << " calls: work went on after the failure";
    EXPECT_EQ(in_flight.load(), 0) << "chunk " << chunk;
  }
}

// From a capture directory: every frame is checked against the manifest's
// checksum before it is used.
TEST(Dataset, RefusesAFrameThatDoesNotMatchItsChecksum) {
  World w;
  std::vector<image::Image> frames;
  CaptureManifest m = Capture(w, &frames);
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("matscan_geometry_checksum_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  for (int i = 0; i < m.frames_size(); ++i) {
    const std::string path = (dir / m.frames(i).file()).string();
    image::WritePng(path, frames[static_cast<size_t>(i)]);
    m.mutable_frames(i)->set_sha256(Sha256Hex(ReadFileToString(path)));
  }
  WriteMessage((dir / "capture.txtpb").string(), m);
  DatasetOptions options;
  options.fusion.voxel_size = 0.002;  // as SphereDataset: this test is about the frames
  EXPECT_GT(BuildDataset(dir.string(), options).points_size(), 0);
  // One byte of one frame changed on disk.
  const std::string victim = (dir / m.frames(3).file()).string();
  std::string bytes = ReadFileToString(victim);
  bytes[bytes.size() / 2] ^= 0x5a;
  std::ofstream(victim, std::ios::binary) << bytes;
  try {
    BuildDataset(dir.string(), options);
    ADD_FAILURE() << "an altered frame was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("checksum"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(m.frames(3).file()), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

TEST(Dataset, RefusesIncompleteAndLightSpinCaptures) {
  World w;
  std::vector<image::Image> frames;
  CaptureManifest m = Capture(w, &frames);
  CaptureManifest spin = m;
  spin.mutable_plan()->set_mode(LIGHT_SPIN);
  EXPECT_THROW(BuildDatasetFromFrames(spin, frames, {}), std::runtime_error);
  CaptureManifest spin_rig = m;
  spin_rig.mutable_calibration()->set_mode(LIGHT_SPIN);
  EXPECT_THROW(BuildDatasetFromFrames(spin_rig, frames, {}), std::runtime_error);
  // Aborted (with the device's reason) and still in progress.
  for (CaptureManifest::State state : {CaptureManifest::ABORTED, CaptureManifest::IN_PROGRESS}) {
    CaptureManifest partial = m;
    partial.set_state(state);
    partial.set_abort_reason(state == CaptureManifest::ABORTED ? "emergency stop" : "");
    try {
      BuildDatasetFromFrames(partial, frames, {});
      FAIL() << "a capture in state " << CaptureManifest::State_Name(state) << " was accepted";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("not complete"), std::string::npos) << e.what();
      if (state == CaptureManifest::ABORTED) {
        EXPECT_NE(std::string(e.what()).find("emergency stop"), std::string::npos) << e.what();
      }
    }
  }
  // A light the calibration does not have.
  {
    CaptureManifest bad_light = m;
    for (CapturedFrame& f : *bad_light.mutable_frames()) {
      if (f.kind() == CapturedFrame::LIGHT) {
        f.set_light(99);
        break;
      }
    }
    try {
      BuildDatasetFromFrames(bad_light, frames, {});
      FAIL() << "a frame of light 99 was accepted";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("uses light 99"), std::string::npos) << e.what();
    }
  }
  // A view missing one gray-code frame.
  CaptureManifest missing = m;
  missing.mutable_frames(5)->set_pattern(1);
  try {
    BuildDatasetFromFrames(missing, frames, {});
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("incomplete"), std::string::npos) << e.what();
  }
  // A light frame and a gray-code frame of another size: each named.
  for (int kind : {CapturedFrame::LIGHT, CapturedFrame::PATTERN}) {
    int index = -1;
    for (int i = 0; i < m.frames_size() && index < 0; ++i) {
      if (m.frames(i).kind() == kind && (kind == CapturedFrame::LIGHT || m.frames(i).pattern() >= 2)) index = i;
    }
    ASSERT_GE(index, 0);
    std::vector<image::Image> resized = frames;
    resized[static_cast<size_t>(index)].width /= 2;
    resized[static_cast<size_t>(index)].rgb.resize(resized[static_cast<size_t>(index)].pixels() * 3);
    try {
      BuildDatasetFromFrames(m, resized, {});
      FAIL() << "a frame of another size was accepted";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(m.frames(index).file() + " is "), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace matscan::geometry

namespace matscan::geometry {
namespace {

TEST(Dataset, ObservationsAreInTheLocalFrame) {
  World w;
  const Dataset d = SphereDataset(w);
  const RegionObservations obs = ObservationsOfPoints(d, {});
  ASSERT_GT(obs.observations_size(), 1000);
  // The test's light frame is 0.8 cos(light, normal): the local light
  // direction's z is that cosine.
  int checked = 0, off = 0;
  for (const Observation& o : obs.observations()) {
    EXPECT_NEAR(std::hypot(o.light().x(), o.light().y(), o.light().z()), 1, 1e-9);
    EXPECT_GT(o.view().z(), 0);  // only points facing the camera were mapped
    EXPECT_GT(o.irradiance(), 0);
    if (o.light().z() > 0.2 && o.color().r() > 0.05) {
      ++checked;
      off += std::abs(o.color().r() / 0.8 - o.light().z()) > 0.08;
    }
  }
  EXPECT_GT(checked, 500);
  EXPECT_LT(off, checked / 50);
  EXPECT_THROW(ObservationsOfPoints(d, {static_cast<uint32_t>(d.points_size())}), std::invalid_argument);
  // The first index past the last point (not only far past it).
  EXPECT_THROW(ObservationsOfPoints(d, {static_cast<uint32_t>(d.points_size() / 3)}), std::invalid_argument);
}

// Correspondences of the test world's camera and projector looking at a
// plane through `point` with normal `normal` (rig frame) where `in_front(x)`
// holds for camera column x, and at the same plane `step` metres farther
// along the camera's axis elsewhere: each camera pixel decodes to the
// projector pixel that lights the point its centre sees (exact, quantised).
Correspondences PlaneCorrespondences(const PinholeDevice& cam, const PinholeDevice& proj, const Eigen::Vector3d& point,
                                     const Eigen::Vector3d& normal, double step, int step_column) {
  Correspondences c;
  c.width = cam.width();
  c.height = cam.height();
  c.projector_width = proj.width();
  c.projector_height = proj.height();
  c.projector_pixel.assign(static_cast<size_t>(c.width) * c.height, -1);
  for (int y = 0; y < c.height; ++y) {
    for (int x = 0; x < c.width; ++x) {
      const Eigen::Vector3d d = cam.Ray({x, y});
      const Eigen::Vector3d on = point + (x >= step_column ? step : 0.0) * cam.axis();
      const double t = (on - cam.center()).dot(normal) / d.dot(normal);
      Eigen::Vector2d px;
      double depth;
      if (!(t > 0) || !proj.Project(cam.center() + t * d, &px, &depth)) continue;
      const long u = std::lround(px.x()), v = std::lround(px.y());
      if (u < 0 || v < 0 || u >= proj.width() || v >= proj.height()) continue;
      c.projector_pixel[static_cast<size_t>(y) * c.width + x] = static_cast<int32_t>(v * proj.width() + u);
    }
  }
  return c;
}

// The camera position of a projector pixel fitted over its neighbours
// (subpixel_window) takes out most of the quantisation of the camera pixels
// it covers: the points of a slanted plane lie much closer to it than with
// each projector pixel's own centroid, and a depth step stays a step (no
// point between the two surfaces).
TEST(Triangulate, SubpixelFitLowersTheQuantisationNoiseAndKeepsSteps) {
  const World w;
  const PinholeDevice cam = PinholeDevice::FromCalibration(w.calibration.camera(), w.calibration.camera_pose(), "camera");
  const PinholeDevice proj = PinholeDevice::FromCalibration(w.calibration.projector(), w.calibration.projector_pose(), "projector");
  const Eigen::Vector3d point(0, 0, 0.06), normal = Eigen::Vector3d(0.3, -1, 0.4).normalized();
  const double step = 0.01;
  const Correspondences c = PlaneCorrespondences(cam, proj, point, normal, step, cam.width() / 2);
  auto rms = [&](int window, size_t* between) {
    TriangulationOptions options;
    options.subpixel_window = window;
    const std::vector<ViewPoint> points = Triangulate(c, cam, proj, options);
    double sq = 0;
    *between = 0;
    for (const ViewPoint& p : points) {
      const double near = (p.position - point).dot(normal);
      const double far = (p.position - point - step * cam.axis()).dot(normal);
      const double off = std::min(std::abs(near), std::abs(far));
      sq += off * off;
      *between += off > 0.25 * std::abs(step * cam.axis().dot(normal));
    }
    EXPECT_GT(points.size(), 5000u);
    return std::sqrt(sq / points.size());
  };
  size_t between0, between1;
  const double own = rms(0, &between0), fitted = rms(1, &between1);
  EXPECT_LT(fitted, 0.5 * own) << "RMS off the plane: " << fitted << " m fitted, " << own << " m own centroid";
  EXPECT_EQ(between1, 0u) << "points between the two sides of the step";
}

TEST(Ply, RoundTripsWithMaterialsAndFaces) {
  PlyCloud c;
  c.vertices.resize(3);
  c.vertices[1].x = 1.5f;
  c.vertices[2].red = 200;
  c.vertices[2].region = 7;
  c.vertices[2].material = 3;
  c.faces.push_back({0, 1, 2});
  c.materials[3] = "faux suede";
  const std::string path = "/tmp/matscan_ply_test_" + std::to_string(::getpid()) + ".ply";
  WritePly(path, c);
  const PlyCloud back = ReadPly(path);
  ASSERT_EQ(back.vertices.size(), 3u);
  EXPECT_EQ(back.vertices[1].x, 1.5f);
  EXPECT_EQ(back.vertices[2].red, 200);
  EXPECT_EQ(back.vertices[2].region, 7);
  EXPECT_EQ(back.materials.at(3), "faux suede");
  ASSERT_EQ(back.faces.size(), 1u);
  EXPECT_EQ(back.faces[0][2], 2u);
  std::remove(path.c_str());
  c.faces.push_back({0, 1, 9});
  EXPECT_THROW(WritePly(path, c), std::runtime_error);
}

}  // namespace
}  // namespace matscan::geometry
