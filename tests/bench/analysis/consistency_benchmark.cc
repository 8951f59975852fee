// Signature consistency (thesis 10.1, "unique and consistent signatures";
// issue 10 item 10): every material of the default training set on four
// shapes and poses - a sphere, a box, a cylinder and a tilted box - in one
// simulated capture (real simulator and agent, the sim's default noise),
// each shape's points (by the renderer's part truth) fitted on their own
// and classified. Prints whether each is classified as itself and the
// within-material (same material, another shape) and between-material
// signature distances (BRDF space, as the classifier measures), and writes
// them as a PNG histogram.
//
// Usage: matscan_consistency_benchmark [--size WxH] [--materials a,b] [--png F] [--keep DIR]
// (default 320x240, all thirteen; Google Benchmark flags are ignored).

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "proto/message_io.h"
#include "rig_agent/sim/dataset_truth.h"
#include "tests/rig_agent/scan_fixture.h"
#include "worker/analysis/region_analysis.h"
#include "worker/geometry/dataset_views.h"
#include "worker/reflectance/brdf.h"
#include "worker/segmentation/image_io.h"
#include "worker/training/training_set.h"

namespace matscan {
namespace {
namespace fs = std::filesystem;

const char* kShapes[] = {"sphere", "box", "cylinder", "tilted box"};

std::string SceneText(const std::string& material) {
  std::ostringstream s;
  s << "name: \"consistency\"\ncalibration_file: \"rig.txtpb\"\nuse_default_materials: true\nseed: 21\n"
       "materials { name: \"turntable felt\" model: RADIOMETRIC signature { specular_color { r: 0.01 g: 0.01 b: 0.01 }"
       " diffuse_color { r: 0.008 g: 0.008 b: 0.009 } lobes { cxy: -1 cz: 1 n: 2 } diffuse { cd: 1 n: 0 } } }\n"
       "objects { name: \"turntable\" fixture: true parts { name: \"top\" material: \"turntable felt\" disc { radius: 0.2 } } }\n"
       "objects { name: \"shapes\"\n"
    << "  parts { name: \"sphere\" material: \"" << material
    << "\" sphere { radius: 0.035 } placement { translation { x: -0.06 y: -0.05 z: 0.035 } } }\n"
    << "  parts { name: \"box\" material: \"" << material
    << "\" box { size { x: 0.05 y: 0.05 z: 0.05 } } placement { translation { x: 0.06 y: -0.05 z: 0.025 } rotation_axis { z: 1 } rotation_deg: 30 } }\n"
    << "  parts { name: \"cylinder\" material: \"" << material
    << "\" cylinder { radius: 0.03 height: 0.07 } placement { translation { x: -0.06 y: 0.06 } } }\n"
    << "  parts { name: \"tilted box\" material: \"" << material
    << "\" box { size { x: 0.06 y: 0.04 z: 0.03 } } placement { translation { x: 0.06 y: 0.06 z: 0.03 } rotation_axis { x: 1 y: 1 } rotation_deg: 35 } }\n"
    << "}\n";
  return s.str();
}

// A histogram of the two distance lists (within: blue, between: red) as an
// RGB image, distances 0..max in `bins` bins, bar heights as shares.
segmentation::RgbImage Histogram(const std::vector<double>& within, const std::vector<double>& between) {
  const int bins = 60, bar = 8, height = 240, margin = 20, top_margin = 60, bottom_margin = 40;
  double max = 0;
  for (double d : within) max = std::max(max, d);
  for (double d : between) max = std::max(max, d);
  max = std::max(max, 1e-9);
  auto counts = [&](const std::vector<double>& v) {
    std::vector<double> c(bins, 0);
    for (double d : v) c[std::min(bins - 1, static_cast<int>(d / max * bins))] += 1.0 / std::max<size_t>(1, v.size());
    return c;
  };
  const std::vector<double> a = counts(within), b = counts(between);
  double top = 1e-9;
  for (int i = 0; i < bins; ++i) top = std::max({top, a[i], b[i]});
  segmentation::RgbImage im;
  im.width = bins * bar + 2 * margin;
  im.height = height + top_margin + bottom_margin;
  im.rgb.assign(static_cast<size_t>(im.width) * im.height * 3, 255);
  auto fill = [&](int x0, int x1, double share, std::array<uint8_t, 3> c) {
    const int h = static_cast<int>(share / top * height);
    for (int y = top_margin + height - h; y < top_margin + height; ++y) {
      for (int x = x0; x < x1; ++x) {
        uint8_t* p = im.pixel(x, y);
        for (int k = 0; k < 3; ++k) p[k] = static_cast<uint8_t>(p[k] == 255 ? c[k] : (p[k] + c[k]) / 2);
      }
    }
  };
  for (int i = 0; i < bins; ++i) {
    fill(margin + i * bar, margin + i * bar + bar - 1, a[i], {40, 90, 220});
    fill(margin + i * bar, margin + i * bar + bar - 1, b[i], {220, 50, 40});
  }
  for (int x = margin; x < margin + bins * bar; ++x) {
    uint8_t* p = im.pixel(x, top_margin + height);
    p[0] = p[1] = p[2] = 0;
  }
  // Labels (OpenCV draws text; BGR and RGB agree on these greys, the
  // colours are swapped by hand).
  cv::Mat m(im.height, im.width, CV_8UC3, im.rgb.data());
  char text[128];
  cv::putText(m, "signature distance (BRDF space) between shapes", cv::Point(margin, 20), cv::FONT_HERSHEY_SIMPLEX,
              0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::putText(m, "same material", cv::Point(margin, 42), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(40, 90, 220), 1,
              cv::LINE_AA);
  cv::putText(m, "different materials", cv::Point(margin + 140, 42), cv::FONT_HERSHEY_SIMPLEX, 0.5,
              cv::Scalar(220, 50, 40), 1, cv::LINE_AA);
  cv::putText(m, "bar: share of the pairs", cv::Point(margin + 330, 42), cv::FONT_HERSHEY_SIMPLEX, 0.45,
              cv::Scalar(90, 90, 90), 1, cv::LINE_AA);
  for (int t = 0; t <= 4; ++t) {
    const int x = margin + t * bins * bar / 4;
    std::snprintf(text, sizeof text, "%.2f", max * t / 4);
    cv::putText(m, text, cv::Point(std::max(0, x - 12), top_margin + height + 20), cv::FONT_HERSHEY_SIMPLEX, 0.45,
                cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  return im;
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(q * (v.size() - 1))];
}

}  // namespace
}  // namespace matscan

int main(int argc, char** argv) {
  using namespace matscan;
  int width = 320, height = 240;
  std::string png = "consistency.png", keep;
  std::vector<std::string> materials;
  for (const Material& m : DefaultTrainingSet().materials()) materials.push_back(m.name());
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--size" && i + 1 < argc) {
      if (std::sscanf(argv[++i], "%dx%d", &width, &height) != 2) return 2;
    } else if (a == "--materials" && i + 1 < argc) {
      materials.clear();
      std::stringstream s(argv[++i]);
      for (std::string item; std::getline(s, item, ',');) materials.push_back(item);
    } else if (a == "--png" && i + 1 < argc) {
      png = argv[++i];
    } else if (a == "--keep" && i + 1 < argc) {
      keep = argv[++i];
    } else if (a.rfind("--benchmark", 0) != 0) {
      std::fprintf(stderr, "usage: %s [--size WxH] [--materials a,b] [--png F] [--keep DIR]\n", argv[0]);
      return 2;
    }
  }
  const std::string root =
      keep.empty() ? (fs::temp_directory_path() / ("matscan_consistency_" + std::to_string(::getpid()))).string() : keep;
  fs::create_directories(root);
  const TrainingIndex index(DefaultTrainingSet());
  const std::vector<MapMaterial> table = analysis::MaterialTable(DefaultTrainingSet());
  analysis::RegionAnalysisOptions options;
  struct Fit {
    std::string material, shape;
    std::vector<double> response;
  };
  std::vector<Fit> fits;
  int right = 0, total = 0;
  std::printf("%-12s %-11s %7s %-12s %-9s %8s\n", "material", "shape", "points", "answer", "status", "distance");
  try {
    for (const std::string& material : materials) {
      const std::string dir = root + "/" + material;
      fs::create_directories(dir);
      const std::string text_path = dir + "/shapes.txtpb";
      std::ofstream(text_path) << SceneText(material);
      std::string scene = dir + "/scene.txtpb";
      if (keep.empty() || !fs::exists(dir + "/capture/capture.txtpb")) {
        std::fprintf(stderr, "%s: capturing at %dx%d...\n", material.c_str(), width, height);
        scene = matscan::testing::Capture(text_path, width, height, dir, false, /*noise_free=*/false);
      }
      const Dataset d = geometry::BuildDataset(dir + "/capture", geometry::DatasetOptions());
      const std::vector<std::string> part = PartTruthOfPoints(d, scene);
      for (const char* shape : kShapes) {
        // The shape's points as region 0 (every other point in none), its
        // observations capped as the analysis gathers them.
        std::vector<uint32_t> region_of_point(part.size(), 1);
        uint32_t points = 0;
        for (size_t i = 0; i < part.size(); ++i) {
          if (part[i] == std::string("shapes/") + shape) region_of_point[i] = 0, ++points;
        }
        if (points == 0) continue;
        const RegionObservations obs = geometry::ObservationsOfRegions(
            d, region_of_point, 1, static_cast<size_t>(options.max_fit_observations))[0];
        const MapRegion r = analysis::AnalyzeRegion(obs, points, index, table, options);
        const Classification& c = r.classification();
        const bool ok = c.status() == "known" && c.material() == material;
        right += ok;
        ++total;
        std::printf("%-12s %-11s %7u %-12s %-9s %8.3f%s\n", material.c_str(), shape, points, c.material().c_str(),
                    c.status().c_str(), c.distance(), ok ? "" : "   <- not itself");
        if (r.has_signature() && r.signature().lobes_size() > 0) {
          fits.push_back({material, shape, ResponseTable(ToBrdf(r.signature(), r.fit_report().model()))});
        }
      }
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "consistency benchmark: %s\n", e.what());
    return 1;
  }
  std::vector<double> within, between;
  for (size_t i = 0; i < fits.size(); ++i) {
    for (size_t j = i + 1; j < fits.size(); ++j) {
      const double dist = BrdfDistance(fits[i].response, fits[j].response);
      (fits[i].material == fits[j].material ? within : between).push_back(dist);
    }
  }
  std::printf("\nclassified as itself: %d of %d shapes\n", right, total);
  for (const auto& [name, v] : std::vector<std::pair<const char*, std::vector<double>*>>{{"within", &within}, {"between", &between}}) {
    std::printf("%-8s material distances: %zu pairs, min %.3f, median %.3f, 90%% %.3f, max %.3f\n", name, v->size(),
                v->empty() ? 0 : *std::min_element(v->begin(), v->end()), Quantile(*v, 0.5), Quantile(*v, 0.9),
                v->empty() ? 0 : *std::max_element(v->begin(), v->end()));
  }
  segmentation::WriteRgbImage(png, Histogram(within, between));
  std::printf("histogram (within blue, between red, shares of each): %s\n", png.c_str());
  if (keep.empty()) fs::remove_all(root);
  return 0;
}
