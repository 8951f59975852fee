// Scene loading and validation, meshes and their hierarchy, the scene
// library, PNG round trips.

#include "rig_agent/sim/scene.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <set>

#include "proto/message_io.h"
#include "rig_agent/sim/geometry.h"
#include "rig_agent/sim/image_io.h"
#include "rig_agent/sim/mesh.h"
#include "rig_agent/sim/render.h"
#include "tests/rig_sim/sim_fixtures.h"
#include "worker/training/training_set.h"

namespace matscan {
namespace {

namespace fs = std::filesystem;
using testing::AddPart;
using testing::MakeScene;
using testing::SetVec;

class TempDir {
 public:
  TempDir() {
    path_ = fs::temp_directory_path() / ("matscan_scene_test_" + std::to_string(::getpid()) + "_" +
                                         std::to_string(counter_++));
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  std::string File(const std::string& name) const { return (path_ / name).string(); }
  std::string path() const { return path_.string(); }

 private:
  static inline int counter_ = 0;
  fs::path path_;
};

void WriteText(const std::string& path, const std::string& text) {
  std::ofstream(path) << text;
}

Scene Minimal() {
  Scene s = MakeScene();
  *s.add_materials() = testing::DefaultMaterial("wood");
  AddPart(&s, "thing", "ball", "wood")->mutable_sphere()->set_radius(0.05);
  return s;
}

// The message of the SceneError `scene` raises.
std::string ErrorOf(const Scene& scene, const std::string& dir = "") {
  try {
    ResolveScene(scene, dir, "scene.txtpb");
  } catch (const SceneError& e) {
    return e.what();
  }
  return "";
}

TEST(SceneTest, ResolvesDefaultsMaterialsAndSize) {
  Scene s = Minimal();
  s.clear_sensor();
  s.clear_materials();
  s.set_use_default_materials(true);
  SceneMaterial* own = s.add_materials();
  own->set_name("rubber");
  *own->mutable_signature() = testing::DefaultMaterial("wood").signature();
  s.set_width(80);
  s.set_height(60);
  const Scene r = ResolveScene(s, "");
  EXPECT_EQ(r.materials_size(), DefaultTrainingSet().materials_size() + 1);
  EXPECT_EQ(r.materials(0).name(), DefaultTrainingSet().materials(0).name());
  EXPECT_EQ(r.materials(r.materials_size() - 1).name(), "rubber");
  EXPECT_EQ(r.materials(r.materials_size() - 1).model(), RADIOMETRIC);
  EXPECT_FALSE(r.use_default_materials());
  EXPECT_EQ(r.sensor().bit_depth(), 8u);
  EXPECT_DOUBLE_EQ(r.sensor().read_noise(), SceneDefaults::kReadNoise);
  EXPECT_DOUBLE_EQ(r.controller().initial_angle_deg(), SceneDefaults::kInitialAngleDeg);
  EXPECT_EQ(r.controller().light_ramp_ms(), SceneDefaults::kLightRampMs);
  // Intrinsics scaled by half about the pixel-centre convention.
  EXPECT_EQ(r.calibration().camera().width(), 80u);
  EXPECT_DOUBLE_EQ(r.calibration().camera().fx(), s.calibration().camera().fx() / 2);
  EXPECT_DOUBLE_EQ(r.calibration().camera().cx(), (s.calibration().camera().cx() + 0.5) / 2 - 0.5);
  EXPECT_EQ(r.calibration().mode(), TURNTABLE);
  EXPECT_TRUE(ValidateScene(r).empty());
  // An explicit zero is kept.
  s.mutable_sensor()->set_read_noise(0);
  s.mutable_controller()->set_initial_angle_deg(0);
  const Scene zero = ResolveScene(s, "");
  EXPECT_EQ(zero.sensor().read_noise(), 0);
  EXPECT_EQ(zero.controller().initial_angle_deg(), 0);
}

TEST(SceneTest, ErrorsNameTheFieldAndTheProblem) {
  struct Case {
    std::function<void(Scene*)> mutate;
    std::string expected;
  };
  const std::vector<Case> cases = {
      {[](Scene* s) { s->mutable_objects(0)->mutable_parts(0)->set_material("wod"); },
       "scene.txtpb: objects[0] (thing).parts[0] (ball): material 'wod' is not in the library"},
      {[](Scene* s) { s->mutable_objects(0)->mutable_parts(0)->mutable_sphere()->set_radius(-1); },
       "objects[0] (thing).parts[0] (ball).sphere.radius must be > 0"},
      {[](Scene* s) { s->mutable_objects(0)->mutable_parts(0)->clear_shape(); }, "parts[0] (ball): no shape"},
      {[](Scene* s) { *s->add_materials() = testing::DefaultMaterial("wood"); }, "material 'wood' is defined twice"},
      {[](Scene* s) { s->mutable_materials(0)->mutable_signature()->mutable_lobes(0)->set_n(-2); },
       "materials[0] (wood): lobes[0].n must be > 0"},
      {[](Scene* s) { s->mutable_calibration()->clear_lights(); }, "calibration.lights: the controller has 1..8 lights"},
      {[](Scene* s) { s->mutable_calibration()->mutable_camera()->set_fx(0); }, "calibration.camera: fx and fy must be > 0"},
      {[](Scene* s) { s->mutable_calibration()->mutable_camera_pose()->set_rotation(0, 2); },
       "calibration.camera_pose.rotation is not orthonormal"},
      {[](Scene* s) { s->mutable_calibration()->mutable_turntable_axis()->Clear(); },
       "calibration.turntable_axis must be a non-zero vector"},
      {[](Scene* s) { s->mutable_sensor()->set_bit_depth(12); }, "sensor.bit_depth must be 8 or 16"},
      {[](Scene* s) { s->set_width(100); }, "width and height: set both or neither"},
      {[](Scene* s) { s->clear_objects(); }, "objects: the scene has none"},
      {[](Scene* s) {
         ClipPlane* c = s->mutable_objects(0)->mutable_parts(0)->add_clip();
         SetVec(c->mutable_normal(), {0, 0, 1});
         c->set_material("gold");
       },
       "parts[0] (ball).clip[0]: material 'gold' is not in the library"},
      {[](Scene* s) { s->mutable_objects(0)->mutable_parts(0)->mutable_mesh()->set_ply("missing.ply"); },
       "parts[0] (ball).mesh: "},
      {[](Scene* s) { s->set_calibration_file("nowhere.txtpb"); }, "both calibration and calibration_file are set"},
      {[](Scene* s) { s->clear_calibration(); }, "calibration: missing"},
      {[](Scene* s) { SetVec(s->mutable_objects(0)->mutable_parts(0)->mutable_placement()->mutable_scale(), {1, 0, 1}); },
       "placement.scale: components must be > 0"},
      {[](Scene* s) { s->mutable_objects(0)->mutable_parts(0)->mutable_albedo_noise()->set_amplitude(0.5); },
       "albedo_noise.scale must be > 0"},
  };
  for (const Case& c : cases) {
    Scene s = Minimal();
    c.mutate(&s);
    const std::string error = ErrorOf(s);
    EXPECT_NE(error.find(c.expected), std::string::npos) << "got: " << error << "\nexpected: " << c.expected;
    EXPECT_EQ(error.find('\n'), std::string::npos) << error;
  }
  EXPECT_EQ(ErrorOf(Minimal()), "");
}

TEST(SceneTest, LoadsFilesWithACalibrationFileAndRelativeMeshes) {
  TempDir dir;
  WriteMessage(dir.File("rig.txtpb"), testing::MakeCalibration());
  TriangleMesh tetra;
  tetra.vertices = {{0, 0, 0}, {0.05, 0, 0}, {0, 0.05, 0}, {0, 0, 0.05}};
  tetra.triangles = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  fs::create_directories(dir.File("meshes"));
  WritePly(dir.File("meshes/tetra.ply"), tetra);
  WriteText(dir.File("scene.txtpb"), R"(
name: "from file"
calibration_file: "rig.txtpb"
use_default_materials: true
objects { name: "t" parts { name: "tetra" material: "glass" mesh { ply: "meshes/tetra.ply" } } }
)");
  const Scene s = LoadScene(dir.File("scene.txtpb"));
  EXPECT_TRUE(s.calibration_file().empty());
  EXPECT_EQ(s.calibration().camera().width(), 160u);
  EXPECT_TRUE(fs::path(s.objects(0).parts(0).mesh().ply()).is_absolute());
  Renderer renderer(s, {.threads = 1});
  EXPECT_EQ(renderer.PartNames(), std::vector<std::string>{"t/tetra"});

  WriteText(dir.File("typo.txtpb"), "name: \"x\"\nmaterails { name: \"y\" }\n");
  try {
    LoadScene(dir.File("typo.txtpb"));
    FAIL();
  } catch (const SceneError& e) {
    EXPECT_NE(std::string(e.what()).find("typo.txtpb"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("line 2"), std::string::npos) << e.what();
  }
  WriteText(dir.File("nocal.txtpb"), "calibration_file: \"absent.txtpb\"\n");
  try {
    LoadScene(dir.File("nocal.txtpb"));
    FAIL();
  } catch (const SceneError& e) {
    EXPECT_NE(std::string(e.what()).find("calibration_file"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("absent.txtpb"), std::string::npos) << e.what();
  }
}

TriangleMesh Icosphere(int subdivisions, double radius) {
  const double t = (1 + std::sqrt(5.0)) / 2;
  TriangleMesh m;
  m.vertices = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  m.triangles = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                 {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
                 {3, 8, 9},  {4, 9, 5},  {2, 4, 11},  {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (auto& v : m.vertices) v = Normalized(v);
  for (int s = 0; s < subdivisions; ++s) {
    std::map<std::pair<uint32_t, uint32_t>, uint32_t> mid;
    auto midpoint = [&](uint32_t a, uint32_t b) {
      const auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      m.vertices.push_back(Normalized(m.vertices[a] + m.vertices[b]));
      return mid[key] = static_cast<uint32_t>(m.vertices.size() - 1);
    };
    std::vector<std::array<uint32_t, 3>> next;
    for (const auto& f : m.triangles) {
      const uint32_t a = midpoint(f[0], f[1]), b = midpoint(f[1], f[2]), c = midpoint(f[2], f[0]);
      next.push_back({f[0], a, c});
      next.push_back({f[1], b, a});
      next.push_back({f[2], c, b});
      next.push_back({a, b, c});
    }
    m.triangles = next;
  }
  for (auto& v : m.vertices) v = radius * v;
  m.normals.clear();
  return m;
}

TEST(MeshTest, PlyRoundTripsAsciiAndBinary) {
  TempDir dir;
  TriangleMesh m = Icosphere(2, 0.1);
  ComputeVertexNormals(&m);
  for (bool ascii : {true, false}) {
    const std::string path = dir.File(ascii ? "a.ply" : "b.ply");
    WritePly(path, m, ascii);
    const TriangleMesh back = ReadPly(path);
    ASSERT_EQ(back.vertices.size(), m.vertices.size());
    ASSERT_EQ(back.triangles, m.triangles);
    for (size_t i = 0; i < m.vertices.size(); ++i) {
      EXPECT_NEAR(back.vertices[i].x, m.vertices[i].x, 1e-6);
      EXPECT_NEAR(back.normals[i].z, m.normals[i].z, 1e-5);
    }
  }
}

TEST(MeshTest, MalformedPlyFilesAreRejectedWithTheReason) {
  TempDir dir;
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"solid x\n", "not a PLY file"},
      {"ply\nformat binary_big_endian 1.0\nend_header\n", "unsupported PLY format"},
      {"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
       "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n",
       "out of range"},
      {"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
       "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0\n",
       "ascii body"},
      {"ply\nformat binary_little_endian 1.0\nelement vertex 1000000\nproperty float x\nproperty float y\n"
       "property float z\nend_header\nabc",
       "truncated"},
      {"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
       "0 0 0\n1 0 0\n0 1 0\n",
       "no triangles"},
      {"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n0\n", "lacks x, y or z"},
  };
  for (const auto& [text, expected] : cases) {
    WriteText(dir.File("bad.ply"), text);
    try {
      ReadPly(dir.File("bad.ply"));
      ADD_FAILURE() << "accepted: " << text;
    } catch (const MeshError& e) {
      EXPECT_NE(std::string(e.what()).find(expected), std::string::npos) << e.what();
    }
  }
}

TEST(MeshTest, BvhFindsTheSameClosestHitAsBruteForce) {
  const TriangleMesh m = Icosphere(3, 0.1);
  const sim::MeshBvh bvh(m);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  int hits = 0;
  for (int i = 0; i < 2000; ++i) {
    const V3 o = {0.3 * u(rng), 0.3 * u(rng), 0.3 * u(rng)};
    const V3 d = V3{0.1 * u(rng), 0.1 * u(rng), 0.1 * u(rng)} - o;
    double best = 1e30;
    for (const auto& t : m.triangles) {
      const V3 a = m.vertices[t[0]], e1 = m.vertices[t[1]] - a, e2 = m.vertices[t[2]] - a;
      const V3 p = Cross(d, e2);
      const double det = Dot(e1, p);
      if (std::abs(det) < 1e-300) continue;
      const V3 s = o - a;
      const double bu = Dot(s, p) / det;
      const V3 q = Cross(s, e1);
      const double bv = Dot(d, q) / det;
      const double th = Dot(e2, q) / det;
      if (bu >= 0 && bv >= 0 && bu + bv <= 1 && th > 0) best = std::min(best, th);
    }
    sim::MeshBvh::Hit hit;
    const bool found = bvh.Intersect(o, d, 0, 1e30, false, {}, &hit);
    ASSERT_EQ(found, best < 1e30) << i;
    if (found) {
      ++hits;
      ASSERT_DOUBLE_EQ(hit.t, best) << i;
    }
  }
  EXPECT_GT(hits, 500);
}

// A mesh file that is there but malformed: the renderer, which parses it,
// refuses the scene naming the part and the file's problem.
TEST(MeshTest, AMalformedMeshIsRefusedWithItsPart) {
  TempDir dir;
  WriteText(dir.File("bad.ply"), "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n0\n");
  Scene s = MakeScene(32, 24);
  *s.add_materials() = testing::DefaultMaterial("ceramic");
  AddPart(&s, "ball", "ball", "ceramic")->mutable_mesh()->set_ply(dir.File("bad.ply"));
  const Scene resolved = ResolveScene(s, "");
  try {
    Renderer r(resolved);
    ADD_FAILURE() << "a malformed mesh was accepted";
  } catch (const SceneError& e) {
    EXPECT_NE(std::string(e.what()).find("(ball).mesh"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("lacks x, y or z"), std::string::npos) << e.what();
  }
}

TEST(MeshTest, MeshSphereRendersLikeTheAnalyticSphere) {
  TempDir dir;
  WritePly(dir.File("ball.ply"), Icosphere(4, 0.05));
  auto make = [&](bool mesh) {
    Scene s = MakeScene(320, 240);
    *s.add_materials() = testing::DefaultMaterial("ceramic");
    Part* p = AddPart(&s, "ball", "ball", "ceramic");
    if (mesh) {
      p->mutable_mesh()->set_ply(dir.File("ball.ply"));
    } else {
      p->mutable_sphere()->set_radius(0.05);
    }
    SetVec(p->mutable_placement()->mutable_translation(), {0, 0, 0.05});
    return ResolveScene(s, "");
  };
  Renderer analytic(make(false), {.threads = 2}), meshed(make(true), {.threads = 2});
  RigView view;
  view.light_levels = {1.0};
  const Frame a = analytic.Render(view, true), b = meshed.Render(view, true);
  int inside = 0, differ = 0;
  double depth_error = 0, normal_error = 0;
  for (size_t i = 0; i < a.truth.material_id.size(); ++i) {
    inside += a.truth.material_id[i] != 0;
    if (a.truth.material_id[i] != b.truth.material_id[i]) {
      ++differ;
      continue;
    }
    if (!a.truth.material_id[i]) continue;
    // Away from the silhouette, where a chord's depth error is not magnified.
    const size_t x = i % a.width, y = i / a.width;
    const V3 view = Normalized(testing::PixelRay(analytic.scene().calibration(), x, y));
    const V3 n = {a.truth.normal[3 * i], a.truth.normal[3 * i + 1], a.truth.normal[3 * i + 2]};
    if (-Dot(view, n) < 0.5) continue;
    depth_error = std::max(depth_error, double(std::abs(a.truth.depth[i] - b.truth.depth[i])));
    double dot = 0;
    for (int k = 0; k < 3; ++k) dot += a.truth.normal[3 * i + k] * b.truth.normal[3 * i + k];
    normal_error = std::max(normal_error, std::acos(std::min(1.0, dot)));
  }
  EXPECT_GT(inside, 1000);
  EXPECT_LT(differ, 0.03 * inside);           // the silhouette's edge pixels
  EXPECT_LT(depth_error, 0.0001);              // 5120 faces on a 5 cm sphere: chords of 27 um
  EXPECT_LT(normal_error, 2 * 3.14159 / 180);  // interpolated normals
}

TEST(MeshTest, RevolutionIsClosedAndSmooth) {
  Revolution r;
  for (auto [rr, z] : {std::pair{0.0, 0.0}, {0.03, 0.0}, {0.03, 0.05}, {0.0, 0.05}}) {
    ProfilePoint* p = r.add_profile();
    p->set_r(rr);
    p->set_z(z);
  }
  r.set_segments(32);
  ASSERT_EQ(ValidateRevolution(r), "");
  const TriangleMesh m = TessellateRevolution(r);
  // Every edge of a closed surface has two faces.
  std::map<std::pair<uint32_t, uint32_t>, int> edges;
  for (const auto& t : m.triangles) {
    for (int k = 0; k < 3; ++k) ++edges[std::minmax(t[k], t[(k + 1) % 3])];
  }
  for (const auto& [edge, count] : edges) EXPECT_EQ(count, 2);
  for (const V3& v : m.vertices) EXPECT_LE(std::hypot(v.x, v.y), 0.03 * 1.001);
  r.set_rib_depth(2);
  EXPECT_NE(ValidateRevolution(r), "");
}

// tests/fuzz/regressions/scene/ (seen reading the limits; a timeout in
// fuzz_scene): a 4.7 kB scene with a 150-point profile, 64 subdivisions and
// 4096 segments asked for 39 million vertices, each limit met on its own;
// the tessellation took minutes and gigabytes. Their product is bounded.
TEST(MeshTest, ARevolutionOfTooManyVerticesIsRefused) {
  Revolution r;
  for (int i = 0; i < 150; ++i) {
    ProfilePoint* p = r.add_profile();
    p->set_r(1 + i % 3);
    p->set_z(i);
  }
  r.set_segments(4096);
  r.set_subdivisions(64);
  EXPECT_EQ(ValidateRevolution(r), "(profile points - 1) x subdivisions x segments makes 39063552 vertices, more than 1048576");
  r.set_segments(96);
  r.set_subdivisions(4);
  EXPECT_EQ(ValidateRevolution(r), "");  // 57 k vertices
}

// Every scene of the library loads, renders, and shows its object.
TEST(SceneLibraryTest, EveryScenesLoadsAndShowsItsObject) {
  const fs::path dir = fs::path(MATSCAN_SOURCE_DIR) / "rig_agent/sim/scenes";
  // The flat swatches (the thesis's) and the balls (the training samples of
  // ops/demo) each cover the default materials, one scene per material.
  std::set<std::string> swatch_materials, ball_materials;
  int scenes = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    if (entry.path().extension() != ".txtpb" || name.rfind("rig", 0) == 0) continue;
    SCOPED_TRACE(name);
    ++scenes;
    const Scene s = LoadScene(entry.path().string(), 160, 120);
    Renderer renderer(s, {.threads = 2});
    RigView view;
    view.light_levels.assign(s.calibration().lights_size(), 1.0);
    const Frame f = renderer.Render(view, true);
    const GroundTruth gt = renderer.TruthMessage(view, f.truth);
    int object = 0, lit = 0;
    for (size_t i = 0; i < f.truth.part_id.size(); ++i) {
      const uint16_t part = f.truth.part_id[i];
      if (part == 0 || gt.parts(part - 1).fixture()) continue;
      ++object;
      lit += f.pixels[3 * i] + f.pixels[3 * i + 1] + f.pixels[3 * i + 2] > 0;
    }
    EXPECT_GT(object, 0.01 * 160 * 120);
    EXPECT_GT(lit, 0.5 * object);
    for (auto [prefix, materials] : {std::pair{"swatch_", &swatch_materials}, std::pair{"ball_", &ball_materials}}) {
      if (name.rfind(prefix, 0) != 0) continue;
      for (const SceneObject& o : s.objects()) {
        if (o.name() == "swatch") EXPECT_TRUE(materials->insert(o.parts(0).material()).second) << "twice";
      }
    }
  }
  EXPECT_GE(scenes, 33);
  std::set<std::string> defaults;
  for (const Material& m : DefaultTrainingSet().materials()) defaults.insert(m.name());
  EXPECT_EQ(swatch_materials, defaults);
  EXPECT_EQ(ball_materials, defaults);
}

TEST(ImageIoTest, PngsKeepChannelOrderAndDepth) {
  for (int bits : {8, 16}) {
    Frame f;
    f.width = 3;
    f.height = 2;
    f.bit_depth = bits;
    const uint16_t top = bits == 8 ? 255 : 65535;
    f.pixels = {top, 0, 0, 0, top, 0, 0, 0, top, 1, 2, 3, 7, 8, 9, top, top, top};
    for (int level : {0, 1, 6, 9}) {  // 0 and 1 unfiltered, the others every row filter
      const image::Image d = image::DecodePng(EncodePng(f, level), "PNG");
      EXPECT_EQ(d.bit_depth, bits);
      EXPECT_EQ(d.channels, 3);
      EXPECT_EQ(d.rgb, f.pixels) << bits << " bits, level " << level;
    }
  }
  EXPECT_THROW(image::DecodePng("not a png", "PNG"), image::ImageError);
  // Found by fuzz_png (tests/fuzz/regressions/png/): a signature that is not
  // quite PNG's went to another of OpenCV's codecs (GDCM), which allocated
  // 2.3 GB. Only the exact signature is decoded.
  std::string almost = EncodePng(Frame{.width = 1, .height = 1, .pixels = {1, 2, 3}}, 1);
  almost[4] = '\t';
  try {
    image::DecodePng(almost, "frame.png");
    ADD_FAILURE() << "a PNG with a wrong signature was decoded";
  } catch (const image::ImageError& e) {
    EXPECT_STREQ(e.what(), "frame.png: not a PNG");
  }
}

// Found reading what fuzz_png could not reach (tests/fuzz/regressions/png/):
// a 69-byte PNG declaring 20000 x 20000 16-bit RGB made OpenCV allocate
// 2.4 GB before it read the data. The header's size is checked first.
TEST(ImageIoTest, APngBeyondThePixelLimitIsRefusedFromItsHeader) {
  auto header = [](uint32_t w, uint32_t h) {
    std::string b("\x89PNG\r\n\x1a\n\0\0\0\x0dIHDR", 16);
    for (uint32_t v : {w, h}) {
      for (int shift = 24; shift >= 0; shift -= 8) b.push_back(static_cast<char>(v >> shift));
    }
    return b + std::string("\x10\x02\0\0\0", 5) + std::string(4, '\0');  // depth 16, RGB; CRC
  };
  try {
    image::DecodePng(header(20000, 20000), "frame.png");
    ADD_FAILURE() << "a 20000 x 20000 PNG header was decoded";
  } catch (const image::ImageError& e) {
    EXPECT_STREQ(e.what(), "frame.png: PNG of 20000 x 20000 pixels, beyond the limit of 67108864");
  }
  // 8192 x 8192 is within the limit: this header fails for its CRC instead.
  try {
    image::DecodePng(header(8192, 8192), "frame.png");
    ADD_FAILURE() << "a truncated PNG was decoded";
  } catch (const image::ImageError& e) {
    EXPECT_EQ(std::string(e.what()).find("beyond the limit"), std::string::npos) << e.what();
  }
}

TEST(ImageIoTest, GroundTruthFilesMatchTheMaps) {
  TempDir dir;
  Scene s = Minimal();
  s = ResolveScene(s, "");
  Renderer renderer(s, {.threads = 2});
  RigView view;
  view.light_levels = {1.0};
  const Frame f = renderer.Render(view, true);
  WriteGroundTruth(dir.path(), renderer.TruthMessage(view, f.truth));
  GroundTruth back;
  ReadMessage(dir.File("ground_truth.pb"), &back);
  EXPECT_EQ(back.width(), 160u);
  EXPECT_EQ(back.materials(0), "wood");
  EXPECT_EQ(back.parts(0).name(), "ball");
  const image::Image material = image::DecodePng(ReadFileToString(dir.File("material.png")), "PNG");
  EXPECT_EQ(material.bit_depth, 16);
  EXPECT_EQ(material.channels, 1);
  for (size_t i = 0; i < f.truth.material_id.size(); ++i) ASSERT_EQ(material.rgb[3 * i], f.truth.material_id[i]);
  const image::Image depth = image::DecodePng(ReadFileToString(dir.File("depth.png")), "PNG");
  for (size_t i = 0; i < f.truth.depth.size(); ++i) ASSERT_NEAR(depth.rgb[3 * i] / 1e4, f.truth.depth[i], 1e-4);
}

}  // namespace
}  // namespace matscan
