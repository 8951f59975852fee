// The object analysis on small synthetic Datasets built here with known
// answers: Method 1 and 2, the points no segmentation saw, a view with no
// points, two materials of one colour, HAC over segments that share only
// some of their observations, the size rule, the map's proto and its PLY.

#include <gtest/gtest.h>

#include <google/protobuf/util/message_differencer.h>
#include <pcl/PCLPointCloud2.h>
#include <pcl/io/ply_io.h>

#include <filesystem>
#include <fstream>
#include <set>

#include <unistd.h>

#include "proto/message_io.h"
#include "worker/analysis/cloud_segmentation.h"
#include "worker/analysis/evaluation.h"
#include "worker/analysis/map_output.h"
#include "worker/analysis/region_analysis.h"
#include "worker/analysis/view_segmentation.h"
#include "worker/geometry/dataset_views.h"
#include "worker/reflectance/synthetic.h"
#include "worker/training/training_set.h"

namespace matscan::analysis {
namespace {

namespace fs = std::filesystem;
using Rgb3 = std::array<float, 3>;

// A W x H grid of points 1 mm apart in the plane z = 0 (normals +z),
// triangulated, seen by `views` views that map point (x, y) to pixel
// (x + shift, y) with per-light colour colour(view, light, x, y).
struct Grid {
  int w = 20, h = 10;
  Dataset d;
  uint32_t Id(int x, int y) const { return static_cast<uint32_t>(y * w + x); }
};

template <class Colour, class Visible>
Grid MakeGrid(int w, int h, int views, int lights, Colour colour, Visible visible, int extra_points = 0) {
  Grid g;
  g.w = w;
  g.h = h;
  g.d.set_object("grid");
  g.d.mutable_calibration()->mutable_camera()->set_width(w + 8);
  g.d.mutable_calibration()->mutable_camera()->set_height(h + 8);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      for (float v : {0.001f * x, 0.001f * y, 0.0f}) g.d.add_points(v);
      for (float v : {0.0f, 0.0f, 1.0f}) g.d.add_normals(v);
    }
  }
  // Points off the grid: no triangle, no view.
  for (int e = 0; e < extra_points; ++e) {
    for (float v : {1.0f + e, 1.0f, 1.0f}) g.d.add_points(v);
    for (float v : {0.0f, 0.0f, 1.0f}) g.d.add_normals(v);
  }
  for (int y = 0; y + 1 < h; ++y) {
    for (int x = 0; x + 1 < w; ++x) {
      for (uint32_t i : {g.Id(x, y), g.Id(x + 1, y), g.Id(x, y + 1)}) g.d.add_triangles(i);
      for (uint32_t i : {g.Id(x + 1, y), g.Id(x + 1, y + 1), g.Id(x, y + 1)}) g.d.add_triangles(i);
    }
  }
  for (int v = 0; v < views; ++v) {
    CameraView* view = g.d.add_views();
    view->mutable_camera_position()->set_z(0.5);
    view->mutable_camera_position()->set_x(0.1 * v);
    std::vector<std::pair<int, int>> seen;
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        if (!visible(v, x, y)) continue;
        view->add_point_index(g.Id(x, y));
        view->add_pixel(static_cast<float>(x + 4));
        view->add_pixel(static_cast<float>(y + 4));
        seen.emplace_back(x, y);
      }
    }
    for (int l = 0; l < lights; ++l) {
      Vec3* p = view->add_light_positions();
      p->set_x(0.3 * std::cos(l));
      p->set_y(0.3 * std::sin(l));
      p->set_z(0.4);
      view->add_light_intensities(1.0);
      ColorObservations* c = view->add_color_observations();
      for (const auto& [x, y] : seen) {
        const Rgb3 rgb = colour(v, l, x, y);
        for (float ch : rgb) c->add_rgb(ch);
      }
    }
  }
  return g;
}

// The image segmentation of one view given by a function of the grid
// position (0 = none), each segment's colour its mean point colour.
template <class Label>
ViewSegmentation MakeViewSegmentation(const Grid& g, int view, Label label) {
  ViewSegmentation s;
  s.set_view(static_cast<uint32_t>(view));
  const CameraView& cv = g.d.views(view);
  std::map<uint32_t, std::array<double, 4>> sum;
  for (int j = 0; j < cv.point_index_size(); ++j) {
    const uint32_t i = cv.point_index(j);
    const uint32_t l = label(static_cast<int>(i % g.w), static_cast<int>(i / g.w));
    s.add_point_segment(l);
    if (!l) continue;
    for (int li = 0; li < cv.color_observations_size(); ++li) {
      for (int c = 0; c < 3; ++c) sum[l][c] += cv.color_observations(li).rgb(3 * j + c);
      sum[l][3] += 1;
    }
  }
  const uint32_t n = sum.empty() ? 0 : sum.rbegin()->first;
  s.set_num_segments(n);
  for (uint32_t l = 1; l <= n; ++l) {
    const auto& v = sum[l];
    s.add_segment_pixels(static_cast<uint32_t>(v[3]));
    for (int c = 0; c < 3; ++c) s.add_segment_rgb(static_cast<float>(v[3] ? v[c] / v[3] : 0));
  }
  return s;
}

std::set<uint32_t> SegmentsOf(const PointSegmentation& s, const Grid& g, int x0, int x1) {
  std::set<uint32_t> out;
  for (int y = 0; y < g.h; ++y) {
    for (int x = x0; x < x1; ++x) out.insert(s.point_segment(static_cast<int>(g.Id(x, y))));
  }
  return out;
}

const Rgb3 kRed{0.3f, 0.05f, 0.05f}, kBlue{0.05f, 0.08f, 0.3f}, kGrey{0.15f, 0.15f, 0.15f};

// Two colours, left and right halves; view 1's boundary is one column off.
TEST(Method1, TwoColoursGiveTwoSegmentsDespiteABoundaryDisagreement) {
  const Grid g = MakeGrid(
      20, 10, 2, 3, [](int, int l, int x, int) { Rgb3 c = x < 10 ? kRed : kBlue; for (float& v : c) v *= 1 + 0.1f * l; return c; },
      [](int, int, int) { return true; });
  std::vector<ViewSegmentation> views{MakeViewSegmentation(g, 0, [](int x, int) { return x < 10 ? 1u : 2u; }),
                                      MakeViewSegmentation(g, 1, [](int x, int) { return x < 11 ? 1u : 2u; })};
  const PointSegmentation s = SegmentCloudMethod1(g.d, views, {});
  EXPECT_EQ(s.num_segments(), 2u);
  ASSERT_EQ(s.point_segment_size(), 200);
  const std::set<uint32_t> left = SegmentsOf(s, g, 0, 10), right = SegmentsOf(s, g, 11, 20);
  EXPECT_EQ(left.size(), 1u);
  EXPECT_EQ(right.size(), 1u);
  EXPECT_NE(*left.begin(), *right.begin());
  EXPECT_EQ(s.unseen_points_filled() + s.unseen_points_alone(), 0u);
}

// The same object cut differently in two views: segments that overlap and
// look alike join (one segment), across views.
TEST(Method1, OverlappingAlikeSegmentsOfTwoViewsJoin) {
  const Grid g = MakeGrid(20, 10, 2, 2, [](int, int, int, int) { return kRed; }, [](int, int, int) { return true; });
  std::vector<ViewSegmentation> views{MakeViewSegmentation(g, 0, [](int x, int) { return x < 8 ? 1u : 2u; }),
                                      MakeViewSegmentation(g, 1, [](int x, int) { return x < 14 ? 1u : 2u; })};
  const PointSegmentation s = SegmentCloudMethod1(g.d, views, {});
  EXPECT_EQ(s.num_segments(), 1u);
}

// A point that no view segmented takes its mesh neighbours' segment; a
// point off the mesh and in no view gets a segment of its own; a view
// without points changes nothing.
TEST(Method1, PointsInNoSegmentAndAViewWithNoPoints) {
  const Grid g = MakeGrid(
      20, 10, 3, 2, [](int, int, int x, int) { return x < 10 ? kRed : kBlue; },
      [](int v, int x, int y) { return v < 2 && !(x == 3 && y == 4) && !(x == 15 && y == 5); }, /*extra_points=*/1);
  ASSERT_EQ(g.d.views(2).point_index_size(), 0);
  std::vector<ViewSegmentation> views;
  for (int v = 0; v < 3; ++v) views.push_back(MakeViewSegmentation(g, v, [](int x, int) { return x < 10 ? 1u : 2u; }));
  ASSERT_EQ(views[2].num_segments(), 0u);
  const PointSegmentation s = SegmentCloudMethod1(g.d, views, {});
  ASSERT_EQ(s.point_segment_size(), 201);
  EXPECT_EQ(s.unseen_points_filled(), 2u);
  EXPECT_EQ(s.unseen_points_alone(), 1u);
  EXPECT_EQ(s.num_segments(), 3u);
  EXPECT_EQ(s.point_segment(static_cast<int>(g.Id(3, 4))), s.point_segment(static_cast<int>(g.Id(2, 4))));
  EXPECT_EQ(s.point_segment(static_cast<int>(g.Id(15, 5))), s.point_segment(static_cast<int>(g.Id(16, 5))));
  const uint32_t alone = s.point_segment(200);
  for (int i = 0; i < 200; ++i) EXPECT_NE(s.point_segment(i), alone);
}

// Two materials of one colour (different gloss, which the stack
// segmentation saw): their segments touch along a boundary the views place
// a column apart, and that is no overlap. Only a lax overlap rule would
// join them.
TEST(Method1, TwoMaterialsOfOneColourStayApart) {
  const Grid g = MakeGrid(20, 10, 2, 2, [](int, int, int, int) { return kGrey; }, [](int, int, int) { return true; });
  std::vector<ViewSegmentation> views{MakeViewSegmentation(g, 0, [](int x, int) { return x < 10 ? 1u : 2u; }),
                                      MakeViewSegmentation(g, 1, [](int x, int) { return x < 11 ? 1u : 2u; })};
  const PointSegmentation strict = SegmentCloudMethod1(g.d, views, {});
  EXPECT_EQ(strict.num_segments(), 2u);
  Method1Options lax;
  lax.min_shared_points = 1;
  lax.min_shared_fraction = 0;
  EXPECT_EQ(SegmentCloudMethod1(g.d, views, lax).num_segments(), 1u);
}

// Alike chromaticity, brightness four times apart (white and black of one
// hue): not joined.
TEST(Method1, BrightnessRatioKeepsOneHueApart) {
  const Grid g = MakeGrid(
      20, 10, 2, 2, [](int, int, int x, int) { return x < 10 ? kGrey : Rgb3{0.6f, 0.6f, 0.6f}; },
      [](int, int, int) { return true; });
  // Both views cut the two halves alike but view 1 also splits the left half.
  std::vector<ViewSegmentation> views{MakeViewSegmentation(g, 0, [](int x, int) { return x < 12 ? 1u : 2u; }),
                                      MakeViewSegmentation(g, 1, [](int x, int) { return x < 10 ? 1u : 2u; })};
  const PointSegmentation s = SegmentCloudMethod1(g.d, views, {});
  EXPECT_EQ(SegmentsOf(s, g, 0, 10).size(), 1u);
  EXPECT_NE(*SegmentsOf(s, g, 0, 10).begin(), *SegmentsOf(s, g, 12, 20).begin());
}

// A sliver (an image segment of a few points along an edge, the pixels
// the smoothing mixed) takes no part: its points, which only this view
// sees, take their mesh neighbours' segment instead of making a region of
// their own.
TEST(Method1, SliversTakeNoPart) {
  auto sliver = [](int x, int y) { return x == 12 && y < 4; };
  const Grid g = MakeGrid(
      20, 10, 2, 2, [](int, int, int x, int) { return x < 10 ? kRed : kBlue; },
      [&](int v, int x, int y) { return v == 1 || !sliver(x, y); });
  std::vector<ViewSegmentation> views{
      MakeViewSegmentation(g, 0, [](int x, int) { return x < 10 ? 1u : 2u; }),
      MakeViewSegmentation(g, 1, [&](int x, int y) { return sliver(x, y) ? 3u : x < 10 ? 1u : 2u; })};
  const PointSegmentation s = SegmentCloudMethod1(g.d, views, {});
  EXPECT_EQ(s.num_segments(), 2u);
  EXPECT_EQ(s.unseen_points_filled(), 4u);
  EXPECT_EQ(s.point_segment(static_cast<int>(g.Id(12, 2))), s.point_segment(static_cast<int>(g.Id(14, 2))));
  Method1Options keep;
  keep.min_segment_points = 1;
  // Kept, the sliver shares no points with anything: a third segment.
  EXPECT_EQ(SegmentCloudMethod1(g.d, views, keep).num_segments(), 3u);
}

TEST(Method1, RefusesAViewSegmentationThatDoesNotFit) {
  const Grid g = MakeGrid(20, 10, 1, 1, [](int, int, int, int) { return kRed; }, [](int, int, int) { return true; });
  ViewSegmentation s = MakeViewSegmentation(g, 0, [](int, int) { return 1u; });
  s.mutable_point_segment()->RemoveLast();
  try {
    SegmentCloudMethod1(g.d, {s}, {});
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("point_segment"), std::string::npos) << e.what();
  }
}

TEST(Method2, TwoColoursAndAnUnseenPoint) {
  const Grid g = MakeGrid(
      20, 10, 2, 2, [](int, int, int x, int) { return x < 10 ? kRed : kBlue; },
      [](int, int x, int y) { return !(x == 5 && y == 5); });
  const PointSegmentation s = SegmentCloudMethod2(g.d, {});
  EXPECT_EQ(s.num_segments(), 2u);
  EXPECT_EQ(SegmentsOf(s, g, 0, 10).size(), 1u);
  EXPECT_EQ(SegmentsOf(s, g, 10, 20).size(), 1u);
  EXPECT_EQ(s.unseen_points_filled(), 1u);
  EXPECT_EQ(s.method(), "mesh-graph");
}

// Method 2 sees only the mean colour: two materials of one colour are one
// segment to it (the thesis's reason to prefer Method 1).
TEST(Method2, TwoMaterialsOfOneColourAreOneSegment) {
  const Grid g = MakeGrid(20, 10, 2, 2, [](int, int, int, int) { return kGrey; }, [](int, int, int) { return true; });
  EXPECT_EQ(SegmentCloudMethod2(g.d, {}).num_segments(), 1u);
}

// Four bands of points: A and B (one material) seen in views 0 and 1; C of
// the same colour seen in views 1 and 2 (one view in common with A and B);
// D seen in views 0 and 1 but darker. A and B merge; C does not (it observed
// other views: half its pairs are one-sided); D does not (brightness).
TEST(SegmentHac, MergesOverSharedObservationsOnly) {
  auto band = [](int x) { return x / 5; };  // 0 A, 1 B, 2 C, 3 D
  const Grid g = MakeGrid(
      20, 4, 3, 3,
      [&](int, int l, int x, int) {
        Rgb3 c = kRed;
        for (float& v : c) v *= (1 + 0.3f * l) * (band(x) == 3 ? 0.25f : 1.0f);
        return c;
      },
      [&](int v, int x, int) { return band(x) == 2 ? v >= 1 : v <= 1; });
  PointSegmentation s;
  s.set_num_segments(4);
  for (int i = 0; i < 80; ++i) s.add_point_segment(static_cast<uint32_t>(band(i % 20)));
  const SegmentHacOptions options;
  const segmentation::HacInput strips = SegmentStrips(g.d, s, options);
  ASSERT_EQ(strips.num_regions, 4);
  ASSERT_EQ(strips.dims, 27);
  // C's view-0 pairs, and A's view-2 pairs, are unobserved: zero.
  EXPECT_EQ(strips.strips[2 * 27 + 0], 0.0);
  EXPECT_GT(strips.strips[2 * 27 + 9], 0.0);
  EXPECT_EQ(strips.strips[0 * 27 + 18], 0.0);
  segmentation::HacResult hac;
  const PointSegmentation merged = ClusterSegments(g.d, s, options, &hac);
  EXPECT_EQ(merged.num_segments(), 3u);
  EXPECT_EQ(merged.point_segment(0), merged.point_segment(5));   // A with B
  EXPECT_NE(merged.point_segment(0), merged.point_segment(10));  // not C
  EXPECT_NE(merged.point_segment(0), merged.point_segment(15));  // not D
  EXPECT_EQ(merged.method(), "hac");
}

// The observations of many regions in one pass: with no cap the same as
// one region at a time; with a cap at most that many, evenly taken, and the
// totals before it.
TEST(Regions, ObservationsOfRegionsCapsEvenly) {
  const Grid g = MakeGrid(20, 10, 2, 6, [](int, int, int, int) { return kRed; }, [](int, int, int) { return true; });
  std::vector<uint32_t> region(200), left;
  for (uint32_t i = 0; i < 200; ++i) {
    region[i] = i % 20 < 10 ? 0 : 1;
    if (region[i] == 0) left.push_back(i);
  }
  const std::vector<RegionObservations> all = geometry::ObservationsOfRegions(g.d, region, 2);
  ASSERT_EQ(all.size(), 2u);
  EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(all[0], geometry::ObservationsOfPoints(g.d, left)));
  EXPECT_EQ(all[0].observations_size(), 100 * 2 * 6);
  std::vector<uint64_t> totals;
  const std::vector<RegionObservations> capped = geometry::ObservationsOfRegions(g.d, region, 2, 250, &totals);
  EXPECT_EQ(capped[0].observations_size(), 250);
  EXPECT_EQ(totals, (std::vector<uint64_t>{1200, 1200}));
  // Evenly: the first kept is within the first 1200/250 + 1, the last near the end.
  auto same = [](const Observation& a, const Observation& b) {
    return google::protobuf::util::MessageDifferencer::Equals(a, b);
  };
  int first = -1, last = -1;
  for (int i = 0; i < all[0].observations_size(); ++i) {
    if (first < 0 && same(all[0].observations(i), capped[0].observations(0))) first = i;
    if (same(all[0].observations(i), capped[0].observations(249))) last = i;
  }
  EXPECT_GE(first, 0);
  EXPECT_LE(first, 5);
  EXPECT_GE(last, 1200 - 5);
}

const TrainingSet& Training() { return DefaultTrainingSet(); }

// The size rule: a region below it is unknown without a fit, however good
// its data; at or above it the same data is fitted and classified.
TEST(Regions, SizeRuleLeavesSmallRegionsUnknownAndUnfitted) {
  const Material& wool = Training().materials(1);
  SwatchCaptureOptions capture;
  capture.seed = 7;
  const RegionObservations obs = SimulateSwatchCapture(wool.samples(0).signature(), RADIOMETRIC, capture);
  const TrainingIndex index(Training());
  const std::vector<MapMaterial> materials = MaterialTable(Training());
  RegionAnalysisOptions options;
  options.min_region_points = 100;
  const MapRegion small = AnalyzeRegion(obs, 99, index, materials, options);
  EXPECT_FALSE(small.fitted());
  EXPECT_EQ(small.classification().status(), "unknown");
  EXPECT_EQ(small.material_id(), 0u);
  EXPECT_FALSE(small.has_fit_report());
  EXPECT_NE(small.classification().reason().find("size rule"), std::string::npos);
  const MapRegion big = AnalyzeRegion(obs, 150, index, materials, options);
  EXPECT_TRUE(big.fitted());
  EXPECT_EQ(big.classification().status(), "known");
  EXPECT_EQ(big.classification().material(), wool.name());
  EXPECT_EQ(materials[big.material_id()].name(), wool.name());
  EXPECT_GT(big.fit_report().observations_used(), 200u);
}

class MapFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = (fs::temp_directory_path() / ("matscan_analysis_" + std::to_string(::getpid()))).string();
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string dir_;
};

// A map of the grid (two regions of ~100 points and the rest), written and
// read back as .pb and .json; its PLY opens with PCL's reader and carries
// every material's header comment.
TEST_F(MapFiles, MapRoundTripsAndItsPlyOpensInPcl) {
  const Grid g = MakeGrid(
      20, 10, 2, 6, [](int, int l, int x, int) { Rgb3 c = x < 10 ? kRed : kBlue; for (float& v : c) v *= 1 + 0.2f * l; return c; },
      [](int, int, int) { return true; });
  PointSegmentation s;
  s.set_num_segments(2);
  for (int i = 0; i < 200; ++i) s.add_point_segment(i % 20 < 10 ? 0 : 1);
  RegionAnalysisOptions options;
  options.min_region_points = 150;  // both below: unknown, no fit (fast)
  const MaterialMap map = BuildMaterialMap(g.d, s, Training(), options);
  ASSERT_EQ(map.regions_size(), 2);
  ASSERT_EQ(map.point_region_size(), 200);
  EXPECT_EQ(map.materials_size(), Training().materials_size() + 1);
  EXPECT_EQ(map.materials(0).name(), "unknown");
  for (const std::string ext : {".pb", ".json"}) {
    WriteMessage(dir_ + "/map" + ext, map);
    MaterialMap back;
    ReadMessage(dir_ + "/map" + ext, &back);
    EXPECT_TRUE(google::protobuf::util::MessageDifferencer::Equals(map, back)) << ext;
  }
  const std::string ply = dir_ + "/materials.ply";
  geometry::WritePly(ply, CloudOfMap(g.d, map));
  pcl::PCLPointCloud2 cloud;
  pcl::PLYReader reader;
  ASSERT_EQ(reader.read(ply, cloud), 0);
  EXPECT_EQ(cloud.width * cloud.height, 200u);
  std::set<std::string> fields;
  for (const auto& f : cloud.fields) fields.insert(f.name);
  // PCL packs red, green, blue into one rgb field.
  for (const char* f : {"x", "y", "z", "normal_x", "rgb", "region", "material"}) EXPECT_TRUE(fields.count(f)) << f;
  std::ifstream in(ply, std::ios::binary);
  std::string line;
  std::set<std::string> comments;
  while (std::getline(in, line) && line != "end_header") {
    if (line.rfind("comment material ", 0) == 0) comments.insert(line);
  }
  for (const MapMaterial& m : map.materials()) {
    EXPECT_TRUE(comments.count("comment material " + std::to_string(m.id()) + " " + m.name())) << m.name();
  }
  EXPECT_EQ(comments.size(), static_cast<size_t>(map.materials_size()));
}

// SegmentView on real pixels: a two-colour image stack and its mapped
// points; the points of each colour fall in one segment each; a view with
// no points gives no segments.
TEST(ViewSegmentation, SegmentsTheObjectPixelsAndAViewWithNoPoints) {
  const Grid g = MakeGrid(20, 10, 2, 2, [](int, int, int x, int) { return x < 10 ? kRed : kBlue; },
                          [](int v, int, int) { return v == 0; });
  std::vector<segmentation::RgbImage> frames(2);
  for (auto& f : frames) {
    f.width = 28;
    f.height = 18;
    f.rgb.assign(28 * 18 * 3, 5);
    for (int y = 4; y < 14; ++y) {
      for (int x = 4; x < 24; ++x) {
        const Rgb3 c = x - 4 < 10 ? kRed : kBlue;
        for (int ch = 0; ch < 3; ++ch) f.pixel(x, y)[ch] = static_cast<uint8_t>(255 * c[ch]);
      }
    }
  }
  ViewSegmentationOptions options;
  // A tiny stack with hard edges: at the strict k = 10 the smoothed edge
  // pixels form rings of their own.
  options.stack.k = 500;
  ViewSegmentationImages images;
  const ViewSegmentation s = SegmentView(g.d, 0, frames, options, &images);
  EXPECT_EQ(s.point_segment_size(), 200);
  std::set<uint32_t> left, right;
  // The interior of each half (the smoothing blurs the outermost pixels).
  for (int j = 0; j < 200; ++j) {
    const int x = j % 20, y = j / 20;
    if (y < 2 || y > 7 || (x % 10) < 2 || (x % 10) > 7) continue;
    (x < 10 ? left : right).insert(s.point_segment(j));
  }
  EXPECT_EQ(left.size(), 1u);
  EXPECT_EQ(right.size(), 1u);
  EXPECT_NE(*left.begin(), *right.begin());
  EXPECT_EQ(left.count(0), 0u);
  EXPECT_NEAR(s.segment_rgb(3 * (*left.begin() - 1)), kRed[0], 0.01);
  // The background two pixels beyond the mask dilation is not the object.
  EXPECT_EQ(images.labels.labels[0], 0u);
  const ViewSegmentation empty = SegmentView(g.d, 1, frames, options);
  EXPECT_EQ(empty.num_segments(), 0u);
  EXPECT_EQ(empty.point_segment_size(), 0);
  // Frames of another size are refused, naming the view.
  std::vector<segmentation::RgbImage> small(1);
  small[0].width = 4;
  small[0].height = 4;
  small[0].rgb.assign(48, 0);
  try {
    SegmentView(g.d, 0, small, options);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("view 0"), std::string::npos) << e.what();
  }
}

// Evaluation: correct = the true material, or unknown for a material the
// training set lacks; a region of two true materials above 5% is
// over-merged.
TEST(Evaluation, CountsCorrectPointsAndOverMergedRegions) {
  MaterialMap map;
  for (const auto& [id, name] : std::vector<std::pair<uint32_t, std::string>>{{0, "unknown"}, {1, "wool"}, {2, "glass"}}) {
    MapMaterial* m = map.add_materials();
    m->set_id(id);
    m->set_name(name);
  }
  for (uint32_t material : {1u, 0u, 2u}) map.add_regions()->set_material_id(material);
  // Region 1 (wool): 18 wool points and 2 glass ones (10%: over-merged);
  // region 2 (unknown): 10 rubber points (right: rubber is not in the set);
  // region 3 (glass): 9 glass, 1 wool (10%: over-merged too), 1 without truth.
  std::vector<std::string> truth;
  for (int i = 0; i < 20; ++i) map.add_point_region(1), truth.push_back(i < 18 ? "wool" : "glass");
  for (int i = 0; i < 10; ++i) map.add_point_region(2), truth.push_back("rubber");
  for (int i = 0; i < 11; ++i) map.add_point_region(3), truth.push_back(i < 9 ? "glass" : i == 9 ? "wool" : "");
  const MapEvaluation e = EvaluateMap(map, truth);
  EXPECT_EQ(e.points, 40u);
  EXPECT_EQ(e.correct, 18u + 10u + 9u);
  EXPECT_EQ(e.over_merged.size(), 2u);
  EXPECT_TRUE(e.outside_all_unknown);
  EXPECT_EQ(e.outside_training, std::set<std::string>{"rubber"});
  EXPECT_NEAR(e.per_material.at("wool").precision, 18.0 / 20, 1e-12);
  EXPECT_NEAR(e.per_material.at("wool").recall, 18.0 / 19, 1e-12);
  EXPECT_EQ(e.confusion.at("glass").at("wool"), 2u);
  // Rubber answered as glass: wrong, and not all outside answered unknown.
  map.mutable_regions(1)->set_material_id(2);
  const MapEvaluation wrong = EvaluateMap(map, truth);
  EXPECT_EQ(wrong.correct, 18u + 9u);
  EXPECT_FALSE(wrong.outside_all_unknown);
}

TEST(Evaluation, AdjustedRandIndex) {
  const std::vector<std::string> truth{"a", "a", "a", "b", "b", "b", ""};
  EXPECT_DOUBLE_EQ(AdjustedRandIndex({7, 7, 7, 2, 2, 2, 9}, truth), 1.0);  // relabelled, the untrue item ignored
  // One item moved: table (1,a) 2, (2,a) 1, (2,b) 3; sum of pairs 4, rows 7,
  // columns 6, 15 pairs: (4 - 42/15) / (13/2 - 42/15) = 1.2 / 3.7.
  EXPECT_NEAR(AdjustedRandIndex({1, 1, 2, 2, 2, 2}, {"a", "a", "a", "b", "b", "b"}), 1.2 / 3.7, 1e-12);
  EXPECT_LT(AdjustedRandIndex({1, 2, 1, 2, 1, 2, 1}, {"a", "a", "a", "b", "b", "b", "b"}), 0.1);
  EXPECT_LT(AdjustedRandIndex({1, 1, 1, 1, 1, 1, 1}, {"a", "a", "a", "b", "b", "b", "b"}), 1e-12);
}

}  // namespace
}  // namespace matscan::analysis
