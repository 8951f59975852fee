// The renderer against closed forms: a lit plane pixel by pixel, shadows
// where geometry puts them, projector pixels where the calibration puts them,
// light-spin frames, turning objects, determinism, the sensor.

#include "rig_agent/sim/render.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/structured_light/graycodepattern.hpp>

#include "rig_agent/sim/gray_code.h"
#include "rig_agent/sim/scene.h"
#include "tests/rig_sim/sim_fixtures.h"
#include "worker/reflectance/brdf.h"

namespace matscan {
namespace {

using testing::AddPart;
using testing::GetVec;
using testing::MakeScene;
using testing::PixelRay;
using testing::SetVec;
using testing::Sub;

// The model's colour at a plane point z = 0 (normal +z), computed here from
// the calibration alone.
Color PlaneColor(const Scene& s, const BrdfParams& brdf, V3 p, int light, double level) {
  const RigCalibration& cal = s.calibration();
  const V3 l = GetVec(cal.lights(light).position());
  const V3 to_light = Sub(l, p);
  const double d2 = Dot(to_light, to_light);
  LocalFrame frame;
  EXPECT_TRUE(MakeLocalFrame({0, 0, 1}, {1, 0, 0}, &frame));
  const V3 u = ToLocal(frame, Normalized(to_light));
  const V3 v = ToLocal(frame, Normalized(Sub(GetVec(cal.camera_pose().translation()), p)));
  Color c = PredictColor(brdf, u, v, level * cal.lights(light).intensity() / d2);
  return c;
}

RigView View(std::vector<double> levels, std::vector<ProjectorShowing> projector = {}, double angle = 0,
             double exposure = 0) {
  RigView v;
  v.light_levels = std::move(levels);
  v.projector = std::move(projector);
  v.table_angle_deg = angle;
  v.exposure_ms = exposure;
  return v;
}

Scene PlaneScene(const std::string& material) {
  Scene s = MakeScene();
  *s.add_materials() = testing::DefaultMaterial(material);
  AddPart(&s, "floor", "plane", material)->mutable_disc();  // radius 0: the whole plane
  return ResolveScene(s, "");
}

TEST(RenderTest, PlaneUnderPointLightMatchesTheModelPixelForPixel) {
  for (const char* material : {"vinyl", "cotton", "velvet", "glass"}) {
    SCOPED_TRACE(material);
    const Scene s = PlaneScene(material);
    const BrdfParams brdf = ToBrdf(s.materials(0).signature(), s.materials(0).model());
    Renderer renderer(s, {.threads = 2});
    RigView view;
    view.light_levels = {0.8};
    const Frame f = renderer.Render(view, true);
    ASSERT_EQ(f.width, 160);
    ASSERT_EQ(f.bit_depth, 16);
    int hits = 0;
    double max_error = 0;
    for (int y = 0; y < f.height; ++y) {
      for (int x = 0; x < f.width; ++x) {
        const size_t i = static_cast<size_t>(y) * f.width + x;
        const V3 d = PixelRay(s.calibration(), x, y);
        const V3 c = GetVec(s.calibration().camera_pose().translation());
        if (d.z >= 0) {
          EXPECT_EQ(f.truth.material_id[i], 0);
          continue;
        }
        const double t = -c.z / d.z;
        const V3 p = c + t * d;
        ++hits;
        EXPECT_EQ(f.truth.material_id[i], 1);
        EXPECT_NEAR(f.truth.depth[i], t, 1e-5 * t);
        EXPECT_NEAR(f.truth.normal[3 * i + 2], 1.0, 1e-6);
        const Color expected = PlaneColor(s, brdf, p, 0, 0.8);
        for (int k = 0; k < 3; ++k) {
          const double got = f.linear[3 * i + k];
          max_error = std::max(max_error, std::abs(got - expected[k]) / std::max(1e-3, expected[k]));
          const double quantised = std::round(std::clamp(expected[k], 0.0, 1.0) * 65535);
          EXPECT_NEAR(f.pixels[3 * i + k], quantised, 1.0) << x << "," << y;
        }
      }
    }
    EXPECT_GT(hits, 100);
    EXPECT_LT(max_error, 1e-5);  // float storage of the transport
  }
}

TEST(RenderTest, BlendFormMaterialsShowEquationSixSixTimesTheLevel) {
  Scene s = MakeScene();
  SceneMaterial m = testing::DefaultMaterial("vinyl");
  m.set_name("vinyl blend");
  m.set_model(BLEND);
  *s.add_materials() = m;
  AddPart(&s, "floor", "plane", "vinyl blend")->mutable_disc();
  s = ResolveScene(s, "");
  const BrdfParams brdf = ToBrdf(m.signature(), BLEND);
  Renderer renderer(s, {.threads = 2});
  const Frame f = renderer.Render(View({0.5}), true);
  const V3 eye = GetVec(s.calibration().camera_pose().translation());
  int checked = 0;
  for (int y = 0; y < f.height; y += 3) {
    for (int x = 0; x < f.width; x += 3) {
      const size_t i = static_cast<size_t>(y) * f.width + x;
      if (!f.truth.material_id[i]) continue;
      const V3 p = eye + f.truth.depth[i] * PixelRay(s.calibration(), x, y);
      // The irradiance does not enter the blend form: any value gives the same colour.
      const Color expected = PlaneColor(s, brdf, p, 0, 123.0);
      for (int k = 0; k < 3; ++k) ASSERT_NEAR(f.linear[3 * i + k], 0.5 * expected[k], 1e-6);
      ++checked;
    }
  }
  EXPECT_GT(checked, 100);
}

TEST(RenderTest, NoiseHasTheSensorModelsStatistics) {
  Scene s = PlaneScene("cotton");
  s.mutable_sensor()->set_noise_free(false);
  s.mutable_sensor()->set_full_well(5000);
  s.mutable_sensor()->set_read_noise(0.004);
  Renderer renderer(s, {.threads = 2});
  RigView view;
  view.light_levels = {0.5};
  view.noise_seed = 42;
  const Frame f = renderer.Render(view);
  double sum = 0, sum_z2 = 0;
  int n = 0;
  for (size_t i = 0; i < f.pixels.size(); ++i) {
    const double clean = f.linear[i];
    if (clean < 0.05 || clean > 0.9) continue;
    const double sigma = std::sqrt(clean / 5000 + 0.004 * 0.004);
    const double z = (f.pixels[i] / 65535.0 - clean) / sigma;
    sum += z;
    sum_z2 += z * z;
    ++n;
  }
  ASSERT_GT(n, 5000);
  EXPECT_NEAR(sum / n, 0.0, 0.05);
  EXPECT_NEAR(std::sqrt(sum_z2 / n), 1.0, 0.05);
}

TEST(RenderTest, ShadowsFallWhereTheGeometrySays) {
  Scene s = MakeScene();
  *s.add_materials() = testing::DefaultMaterial("cotton");
  AddPart(&s, "floor", "plane", "cotton")->mutable_disc()->set_radius(0.5);
  Part* ball = AddPart(&s, "ball", "ball", "cotton");
  ball->mutable_sphere()->set_radius(0.04);
  const V3 centre = {0.02, 0.0, 0.09};
  SetVec(ball->mutable_placement()->mutable_translation(), centre);
  s = ResolveScene(s, "");
  Renderer renderer(s, {.threads = 2});
  RigView view;
  view.light_levels = {1.0};
  const Frame f = renderer.Render(view, true);
  const V3 light = GetVec(s.calibration().lights(0).position());
  const V3 eye = GetVec(s.calibration().camera_pose().translation());
  int shadowed = 0, mismatched = 0;
  for (int y = 0; y < f.height; ++y) {
    for (int x = 0; x < f.width; ++x) {
      const size_t i = static_cast<size_t>(y) * f.width + x;
      if (f.truth.part_id[i] != 1) continue;  // the floor only
      const V3 d = PixelRay(s.calibration(), x, y);
      const V3 p = eye + (-eye.z / d.z) * d;
      // Does the segment p -> light pass through the ball?
      const V3 dir = Sub(light, p), oc = Sub(p, centre);
      const double a = Dot(dir, dir), b = Dot(oc, dir), c = Dot(oc, oc) - 0.04 * 0.04;
      const double disc = b * b - a * c;
      bool in_shadow = false;
      if (disc > 0) {
        const double t = (-b - std::sqrt(disc)) / a;
        in_shadow = t > 0 && t < 1;
      }
      const bool dark = f.linear[3 * i] == 0.f;
      shadowed += in_shadow;
      // Pixels whose shadow test is marginal may go either way.
      const double margin = std::abs(disc) / (a * 0.04 * 0.04);
      if (dark != in_shadow && margin > 0.02) ++mismatched;
    }
  }
  EXPECT_GT(shadowed, 100);
  EXPECT_EQ(mismatched, 0);
}

// Decodes a rendered gray-code sequence with OpenCV and checks each decoded
// projector pixel against the calibration's projection of the pixel's point.
TEST(RenderTest, ProjectorPixelLandsWhereTheCalibrationSays) {
  Scene s = PlaneScene("cotton");
  s.mutable_sensor()->set_bit_depth(8);
  Part* box = AddPart(&s, "box", "box", "cotton");
  SetVec(box->mutable_box()->mutable_size(), {0.05, 0.05, 0.05});
  SetVec(box->mutable_placement()->mutable_translation(), {-0.03, 0.02, 0.025});
  s.mutable_projector_light()->set_intensity(2.0);
  s = ResolveScene(s, "");
  Renderer renderer(s, {.threads = 2});
  const int n = renderer.pattern_count();
  ASSERT_EQ(n, 2 + 2 * (8 + 7));  // 256x128
  std::vector<cv::Mat> captured;
  cv::Mat black, white;
  std::vector<GroundTruthMaps> truth;
  for (int p = 0; p < n; ++p) {
    RigView view;
    view.projector = {{p, 1.0}};
    const Frame f = renderer.Render(view, p == 0);
    if (p == 0) truth.push_back(f.truth);
    cv::Mat grey(f.height, f.width, CV_8UC1);
    for (int i = 0; i < f.width * f.height; ++i) {
      grey.data[i] = static_cast<uint8_t>((f.pixels[3 * i] + f.pixels[3 * i + 1] + f.pixels[3 * i + 2]) / 3);
    }
    if (p == 0) black = grey;
    if (p == 1) white = grey;
    if (p >= 2) captured.push_back(grey);
  }
  cv::structured_light::GrayCodePattern::Params params;
  params.width = 256;
  params.height = 128;
  auto decoder = cv::structured_light::GrayCodePattern::create(params);
  const RigCalibration& cal = s.calibration();
  const V3 eye = GetVec(cal.camera_pose().translation());
  const V3 projector_centre = GetVec(cal.projector_pose().translation());
  int decoded = 0, exact = 0, projected = 0;
  for (int y = 0; y < black.rows; ++y) {
    for (int x = 0; x < black.cols; ++x) {
      const size_t i = static_cast<size_t>(y) * black.cols + x;
      if (white.at<uint8_t>(y, x) - black.at<uint8_t>(y, x) < 40) continue;  // projector shadow
      const float depth = truth[0].depth[i];
      ASSERT_GT(depth, 0);
      const V3 point = eye + depth * PixelRay(cal, x, y);
      const V3 q = testing::DeviceFromRig(cal.projector_pose(), Sub(point, projector_centre));
      const double up = cal.projector().fx() * q.x / q.z + cal.projector().cx();
      const double vp = cal.projector().fy() * q.y / q.z + cal.projector().cy();
      ++projected;
      cv::Point got;
      if (decoder->getProjPixel(captured, x, y, got)) continue;  // true = error
      ++decoded;
      EXPECT_LE(std::abs(got.x - up), 1.0) << x << "," << y;
      EXPECT_LE(std::abs(got.y - vp), 1.0) << x << "," << y;
      exact += got.x == std::lround(up) && got.y == std::lround(vp);
    }
  }
  EXPECT_GT(projected, 2000);
  EXPECT_GT(decoded, 0.95 * projected);
  EXPECT_GT(exact, 0.95 * decoded);
}

TEST(RenderTest, ProjectorCastsItsOwnShadows) {
  Scene s = PlaneScene("cotton");
  Part* ball = AddPart(&s, "ball", "ball", "cotton");
  ball->mutable_sphere()->set_radius(0.03);
  const V3 centre = {0.0, 0.0, 0.12};
  SetVec(ball->mutable_placement()->mutable_translation(), centre);
  s = ResolveScene(s, "");
  Renderer renderer(s, {.threads = 2});
  RigView view;
  view.projector = {{1, 1.0}};
  const Frame f = renderer.Render(view, true);
  const RigCalibration& cal = s.calibration();
  const V3 eye = GetVec(cal.camera_pose().translation());
  const V3 projector = GetVec(cal.projector_pose().translation());
  int shadowed = 0, wrong = 0;
  for (int y = 0; y < f.height; ++y) {
    for (int x = 0; x < f.width; ++x) {
      const size_t i = static_cast<size_t>(y) * f.width + x;
      if (f.truth.part_id[i] != 1) continue;
      const V3 p = eye + f.truth.depth[i] * PixelRay(cal, x, y);
      // Only where the projector's image reaches.
      const V3 q = testing::DeviceFromRig(cal.projector_pose(), Sub(p, projector));
      const double up = cal.projector().fx() * q.x / q.z + cal.projector().cx();
      const double vp = cal.projector().fy() * q.y / q.z + cal.projector().cy();
      if (up < 1 || vp < 1 || up > cal.projector().width() - 2 || vp > cal.projector().height() - 2) continue;
      const V3 dir = Sub(projector, p), oc = Sub(p, centre);
      const double a = Dot(dir, dir), b = Dot(oc, dir), c = Dot(oc, oc) - 0.03 * 0.03;
      const double disc = b * b - a * c;
      const bool in_shadow = disc > 0 && (-b - std::sqrt(disc)) / a > 0;
      const double margin = std::abs(disc) / (a * 0.03 * 0.03);
      shadowed += in_shadow;
      if (margin > 0.02 && in_shadow != (f.linear[3 * i] == 0.f)) ++wrong;
    }
  }
  EXPECT_GT(shadowed, 50);
  EXPECT_EQ(wrong, 0);
}

Scene BoxOnFloor(RigMode mode) {
  Scene s = MakeScene();
  s.mutable_calibration()->set_mode(mode);
  LightSource* second = s.mutable_calibration()->add_lights();
  SetVec(second->mutable_position(), {-0.3, 0.1, 0.4});
  second->set_intensity(0.5);
  *s.add_materials() = testing::DefaultMaterial("wood");
  *s.add_materials() = testing::DefaultMaterial("slate");
  AddPart(&s, "floor", "plane", "slate")->mutable_disc()->set_radius(0.3);
  Part* box = AddPart(&s, "box", "box", "wood");
  SetVec(box->mutable_box()->mutable_size(), {0.08, 0.04, 0.06});
  SetVec(box->mutable_placement()->mutable_translation(), {0.03, 0.02, 0.03});
  return s;
}

TEST(RenderTest, LightSpinFramesDifferOnlyByTheLight) {
  const Scene spin = ResolveScene(BoxOnFloor(LIGHT_SPIN), "");
  Renderer renderer(spin, {.threads = 2});
  RigView a, b;
  a.light_levels = b.light_levels = {1.0, 0.0};
  a.table_angle_deg = 0;
  b.table_angle_deg = 100;
  const Frame fa = renderer.Render(a, true), fb = renderer.Render(b, true);
  // The camera sees the same geometry...
  EXPECT_EQ(fa.truth.material_id, fb.truth.material_id);
  EXPECT_EQ(fa.truth.part_id, fb.truth.part_id);
  EXPECT_EQ(fa.truth.depth, fb.truth.depth);
  EXPECT_EQ(fa.truth.normal, fb.truth.normal);
  // ...under a light that moved.
  EXPECT_NE(fa.pixels, fb.pixels);
  // Exactly as a fixed rig with that light where the spin put it.
  Scene fixed = BoxOnFloor(TURNTABLE);
  const V3 l0 = GetVec(fixed.calibration().lights(0).position());
  SetVec(fixed.mutable_calibration()->mutable_lights(0)->mutable_position(), testing::Rotate(l0, {0, 0, 1}, 100));
  Renderer fixed_renderer(ResolveScene(fixed, ""), {.threads = 2});
  RigView at_zero;
  at_zero.light_levels = {1.0, 0.0};
  const Frame ff = fixed_renderer.Render(at_zero, true);
  EXPECT_EQ(ff.truth.depth, fb.truth.depth);
  ASSERT_EQ(ff.linear.size(), fb.linear.size());
  for (size_t i = 0; i < ff.linear.size(); ++i) ASSERT_NEAR(ff.linear[i], fb.linear[i], 1e-6) << i;
  const auto positions = renderer.LightPositions(100);
  const V3 expected = testing::Rotate(l0, {0, 0, 1}, 100);
  EXPECT_NEAR(positions[0][0], expected.x, 1e-12);
  EXPECT_NEAR(positions[0][1], expected.y, 1e-12);
}

TEST(RenderTest, TurningTheTableTurnsTheObjectNotTheRig) {
  const Scene turning = ResolveScene(BoxOnFloor(TURNTABLE), "");
  // The same box placed by hand where a 63 degree turn takes it.
  Scene by_hand = BoxOnFloor(TURNTABLE);
  for (SceneObject& o : *by_hand.mutable_objects()) {
    o.set_fixed(true);
    Placement* p = o.mutable_placement();
    SetVec(p->mutable_rotation_axis(), {0, 0, 1});
    p->set_rotation_deg(63);
  }
  Renderer a(turning, {.threads = 2}), b(ResolveScene(by_hand, ""), {.threads = 2});
  RigView at63, at0;
  at63.table_angle_deg = 63;
  at63.light_levels = at0.light_levels = {1.0, 1.0};
  const Frame fa = a.Render(at63, true), fb = b.Render(at0, true);
  EXPECT_EQ(fa.truth.part_id, fb.truth.part_id);
  for (size_t i = 0; i < fa.linear.size(); ++i) ASSERT_NEAR(fa.linear[i], fb.linear[i], 2e-6) << i;
  // And it did move.
  RigView zero;
  zero.light_levels = {1.0, 1.0};
  EXPECT_NE(a.Render(zero, true).truth.part_id, fa.truth.part_id);
}

TEST(RenderTest, DeterministicForASeedWhateverTheThreadsAndCache) {
  Scene s = BoxOnFloor(TURNTABLE);
  s.mutable_sensor()->set_noise_free(false);
  s = ResolveScene(s, "");
  Renderer one(s, {.threads = 1, .cache = false}), two(s, {.threads = 2, .cache = true});
  RigView view;
  view.table_angle_deg = 17;
  view.light_levels = {0.7, 0.2};
  view.projector = {{5, 0.6}, {6, 0.4}};
  view.noise_seed = 9;
  const Frame f1 = one.Render(view), f2 = two.Render(view);
  EXPECT_EQ(f1.pixels, f2.pixels);
  // The cache holds the transport of the angle; another light order or a
  // visit to another angle and back changes nothing.
  RigView other = view;
  other.table_angle_deg = 200;
  two.Render(other);
  EXPECT_EQ(two.Render(view).pixels, f1.pixels);
  // Frames served from the cache of an angle already cast: the same frame
  // again, other levels, other patterns, each equal to the uncached render.
  EXPECT_EQ(two.Render(view).pixels, f1.pixels);
  RigView relit = view;
  relit.light_levels = {0.1, 0.9};
  relit.projector = {{1, 1.0}};
  EXPECT_EQ(two.Render(relit).pixels, one.Render(relit).pixels);
  relit.light_levels = {0.0, 0.5};
  relit.projector.clear();
  EXPECT_EQ(two.Render(relit).pixels, one.Render(relit).pixels);
  EXPECT_EQ(two.Render(view).pixels, f1.pixels);
  view.noise_seed = 10;
  EXPECT_NE(two.Render(view).pixels, f1.pixels);
}

TEST(RenderTest, ExposureScalesAndTheSensorClipsAtWhite) {
  Scene s = PlaneScene("ceramic");
  Renderer renderer(s, {.threads = 2});
  RigView base;
  base.light_levels = {0.1};
  RigView doubled = base;
  doubled.exposure_ms = 2 * s.calibration().reference_exposure_ms();
  const Frame a = renderer.Render(base), b = renderer.Render(doubled);
  for (size_t i = 0; i < a.linear.size(); ++i) ASSERT_NEAR(b.linear[i], 2 * a.linear[i], 1e-6 + 1e-6 * a.linear[i]);
  RigView blinding = base;
  blinding.light_levels = {1.0};
  blinding.exposure_ms = 1000 * s.calibration().reference_exposure_ms();
  const Frame c = renderer.Render(blinding, true);
  int white = 0;
  for (size_t i = 0; i < c.pixels.size(); ++i) {
    if (c.linear[i] > 1) {
      ASSERT_EQ(c.pixels[i], 65535);
      ++white;
    }
  }
  EXPECT_GT(white, 1000);
}

TEST(RenderTest, EightBitFramesQuantiseTo255) {
  Scene s = PlaneScene("cotton");
  s.mutable_sensor()->set_bit_depth(8);
  Renderer renderer(s, {.threads = 2});
  RigView view;
  view.light_levels = {1.0};
  const Frame f = renderer.Render(view);
  EXPECT_EQ(f.bit_depth, 8);
  for (size_t i = 0; i < f.pixels.size(); ++i) {
    ASSERT_LE(f.pixels[i], 255);
    ASSERT_NEAR(f.pixels[i], std::round(std::clamp<double>(f.linear[i], 0, 1) * 255), 0.5);
  }
}

TEST(RenderTest, ClipPlanesSplitMaterialsAndCutSurfaces) {
  Scene s = MakeScene();
  *s.add_materials() = testing::DefaultMaterial("wood");
  *s.add_materials() = testing::DefaultMaterial("metal");
  Part* ball = AddPart(&s, "ball", "ball", "wood");
  ball->mutable_sphere()->set_radius(0.06);
  SetVec(ball->mutable_placement()->mutable_translation(), {0, 0, 0.05});
  ClipPlane* cut = ball->add_clip();
  SetVec(cut->mutable_normal(), {0, 0, 1});
  cut->set_offset(0.03);  // the top cap is cut away
  ClipPlane* metal = ball->add_clip();
  SetVec(metal->mutable_normal(), {1, 0, 0});
  metal->set_offset(0.0);  // the +x half is metal
  metal->set_material("metal");
  s = ResolveScene(s, "");
  Renderer renderer(s, {.threads = 2});
  const Frame f = renderer.Render(View({1.0}), true);
  const RigCalibration& cal = s.calibration();
  const V3 eye = GetVec(cal.camera_pose().translation());
  int wood = 0, steel = 0;
  for (int y = 0; y < f.height; ++y) {
    for (int x = 0; x < f.width; ++x) {
      const size_t i = static_cast<size_t>(y) * f.width + x;
      if (!f.truth.material_id[i]) continue;
      const V3 p = eye + f.truth.depth[i] * PixelRay(cal, x, y);
      const V3 local = Sub(p, {0, 0, 0.05});
      EXPECT_LE(local.z, 0.03 + 1e-6);  // nothing of the cut cap is seen
      if (std::abs(local.x) < 1e-4) continue;
      const int expected = local.x > 0 ? 2 : 1;  // metal is materials[1]
      EXPECT_EQ(f.truth.material_id[i], expected);
      (expected == 1 ? wood : steel)++;
    }
  }
  EXPECT_GT(wood, 100);
  EXPECT_GT(steel, 100);
}

TEST(RenderTest, AlbedoNoiseModulatesColourNotGeometry) {
  Scene plain = PlaneScene("cotton");
  Scene textured = plain;
  AlbedoNoise* n = textured.mutable_objects(0)->mutable_parts(0)->mutable_albedo_noise();
  n->set_amplitude(0.3);
  n->set_scale(0.01);
  Scene bumped = textured;
  bumped.mutable_objects(0)->mutable_parts(0)->mutable_albedo_noise()->set_bump(0.5);
  Renderer a(plain, {.threads = 2}), b(textured, {.threads = 2}), c(bumped, {.threads = 2});
  RigView view;
  view.light_levels = {1.0};
  const Frame fa = a.Render(view, true), fb = b.Render(view, true), fc = c.Render(view, true);
  // cotton's specular is 2% of its diffuse: the ratio is nearly the albedo factor.
  double lo = 10, hi = 0;
  for (size_t i = 0; i < fa.linear.size(); ++i) {
    if (fa.linear[i] <= 0.01) continue;
    const double ratio = fb.linear[i] / fa.linear[i];
    lo = std::min(lo, ratio);
    hi = std::max(hi, ratio);
  }
  EXPECT_LT(lo, 0.9);
  EXPECT_GT(hi, 1.1);
  EXPECT_GE(lo, 0.69);
  EXPECT_LE(hi, 1.31);
  // A bump tilts the shading, never the true surface.
  for (const Frame* f : {&fb, &fc}) {
    EXPECT_EQ(fa.truth.normal, f->truth.normal);
    EXPECT_EQ(fa.truth.depth, f->truth.depth);
  }
  EXPECT_NE(fb.pixels, fc.pixels);
  // Deterministic.
  Renderer c2(bumped, {.threads = 1});
  EXPECT_EQ(c2.Render(view).pixels, fc.pixels);
}

TEST(RenderTest, DistortedCameraStillSeesWhereTheCalibrationSays) {
  Scene s = PlaneScene("cotton");
  Intrinsics* k = s.mutable_calibration()->mutable_camera();
  for (double c : {-0.2, 0.05, 0.001, -0.002, 0.0}) k->add_distortion(c);
  Renderer renderer(s, {.threads = 2});
  const Frame f = renderer.Render(View({1.0}), true);
  const RigCalibration& cal = s.calibration();
  const V3 eye = GetVec(cal.camera_pose().translation());
  int checked = 0;
  for (int y = 0; y < f.height; y += 7) {
    for (int x = 0; x < f.width; x += 7) {
      const size_t i = static_cast<size_t>(y) * f.width + x;
      if (!f.truth.material_id[i]) continue;
      // Undistort the pixel by a fixed-point loop of our own; the plane point
      // along that ray must be at the ground truth's depth.
      double xn = (x - k->cx()) / k->fx(), yn = (y - k->cy()) / k->fy();
      double ux = xn, uy = yn;
      for (int it = 0; it < 100; ++it) {
        const double r2 = ux * ux + uy * uy;
        const double radial = 1 + r2 * (-0.2 + r2 * 0.05);
        const double dx = 2 * 0.001 * ux * uy + -0.002 * (r2 + 2 * ux * ux);
        const double dy = 0.001 * (r2 + 2 * uy * uy) + 2 * -0.002 * ux * uy;
        ux = (xn - dx) / radial;
        uy = (yn - dy) / radial;
      }
      const V3 d = testing::RigFromDevice(cal.camera_pose(), {ux, uy, 1});
      const double t = -eye.z / d.z;
      EXPECT_NEAR(f.truth.depth[i], t, 1e-4 * t);
      ++checked;
    }
  }
  EXPECT_GT(checked, 50);
}

TEST(RenderTest, RejectsViewsTheSceneCannotShow) {
  Renderer renderer(PlaneScene("cotton"), {.threads = 1});
  EXPECT_THROW(renderer.Render(View({1.5})), std::invalid_argument);
  EXPECT_THROW(renderer.Render(View({1, 1})), std::invalid_argument);
  EXPECT_THROW(renderer.Render(View({}, {{renderer.pattern_count(), 1}})), std::invalid_argument);
  EXPECT_THROW(renderer.Render(View({}, {}, NAN)), std::invalid_argument);
  EXPECT_THROW(renderer.Render(View({}, {}, 0, -1)), std::invalid_argument);
  EXPECT_THROW(Renderer(PlaneScene("cotton"), {.samples_per_axis = 9}), std::invalid_argument);
}

TEST(RenderTest, GrayCodeSequenceIsOpenCVs) {
  for (auto [w, h] : {std::pair{1024, 768}, {800, 600}, {256, 128}, {640, 480}}) {
    const ProjectorImages images = MakeProjectorImages(w, h);
    cv::structured_light::GrayCodePattern::Params params;
    params.width = w;
    params.height = h;
    auto pattern = cv::structured_light::GrayCodePattern::create(params);
    EXPECT_EQ(images.count(), 2 + static_cast<int>(pattern->getNumberOfPatternImages()));
    std::vector<cv::Mat> expected;
    pattern->generate(expected);
    for (size_t k = 0; k < expected.size(); ++k) {
      ASSERT_EQ(0, std::memcmp(expected[k].data, images.images[k + 2].data(), static_cast<size_t>(w) * h)) << k;
    }
    Scene s = PlaneScene("cotton");
    *s.mutable_calibration()->mutable_projector() = testing::MakeIntrinsics(w, h, w);
    EXPECT_EQ(ProjectorPatternCount(s), images.count());
  }
}

}  // namespace
}  // namespace matscan
