// Classification on rendered captures (issue 15): library scenes captured by
// the real simulator and agent at the default sensor noise (8 views, 6
// lights), turned into Datasets, each material's points picked by the
// renderer's truth, classified against the default training set. The whole
// library is measured by matscan_classify_benchmark; here, the objects where
// the signature metric failed: wood and glaze whose sharp highlights the
// capture never sees, thin cotton laces, metal, and the shoe's two rubbers
// that are not in the set (the white one close to ceramic in colour).

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <set>

#include "tests/rig_agent/rendered_regions.h"
#include "worker/geometry/dataset_views.h"
#include "worker/reflectance/classify.h"
#include "worker/training/training_set.h"

namespace matscan {
namespace {
namespace fs = std::filesystem;

class ClassifyRendered : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    dir_ = (fs::temp_directory_path() / ("matscan_classify_rendered_" + std::to_string(::getpid()))).string();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }
  std::string dir_;
};

TEST_P(ClassifyRendered, EveryMaterialOfTheSetIsItselfAndStrangersAreUnknown) {
  const int width = 320, height = 240;
  const std::string scene_path = testing::Capture(GetParam(), width, height, dir_, false, false);
  const Dataset d = geometry::BuildDataset(dir_ + "/capture", geometry::DatasetOptions{});
  const std::vector<testing::TruthRegion> regions = testing::TruthRegions(d, scene_path, width, height, 1500);
  std::set<std::string> names;
  for (const Material& m : DefaultTrainingSet().materials()) names.insert(m.name());
  const TrainingIndex index(DefaultTrainingSet());
  int checked = 0;
  for (const testing::TruthRegion& r : regions) {
    if (r.fixture || r.points.size() < 50) continue;
    const RegionObservations obs = geometry::ObservationsOfPoints(d, r.points);
    const Classification c =
        ClassifyRegion(index, obs, FitOptions{}, ClassifyOptions{}, static_cast<long long>(r.points.size()))
            .classification;
    ++checked;
    if (names.count(r.material)) {
      EXPECT_EQ(c.status(), "known") << GetParam() << " " << r.material << ": " << c.reason();
      EXPECT_EQ(c.material(), r.material) << GetParam() << ": " << c.reason();
    } else {
      EXPECT_EQ(c.status(), "unknown") << GetParam() << " " << r.material << " (not in the set) answered "
                                       << c.material() << " at " << c.distance() << ", own fit "
                                       << c.own_fit_error();
    }
  }
  EXPECT_GE(checked, 1);
}

INSTANTIATE_TEST_SUITE_P(Library, ClassifyRendered,
                         ::testing::Values("shoe.txtpb", "bowl_and_pepper_shaker.txtpb", "swatch_wood.txtpb"),
                         [](const ::testing::TestParamInfo<std::string>& info) {
                           return info.param.substr(0, info.param.find('.'));
                         });

}  // namespace
}  // namespace matscan
