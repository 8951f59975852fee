// The task graph's planning (coordinator/planner.h), stage by stage, over a
// real JobStore and BlobStore with outputs written by hand: each stage is
// added once, when the stage before it is DONE; a bad output is refused as
// the fault of the task that made it; the results land in SQLite; a
// training scan ends with its sample in the training set.

#include "coordinator/planner.h"

#include <gtest/gtest.h>

#include <map>

#include "analysis.pb.h"
#include "storage/blob_store.h"
#include "storage/job_store.h"
#include "storage/results.h"
#include "tests/coordinator/coordinator_process.h"

namespace matscan::coordinator {
namespace {

class PlannerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    store_ = storage::OpenJobStore(dir_.path() + "/matscan.db");
    blobs_ = std::make_unique<storage::BlobStore>(dir_.path());
    planner_ = std::make_unique<Planner>(*store_, *blobs_, DefaultAnalysisSettings(),
                                         [this](const std::string& sha) { return store_->BlobSize(sha).has_value(); });
  }

  std::string Blob(const std::string& bytes) {
    const std::string sha = blobs_->Put(bytes);
    store_->RecordBlob(sha, bytes.size());
    return sha;
  }

  // An acknowledged capture and its geometry task; returns the object id.
  int64_t Capture(const std::string& name, const std::string& train_material = "") {
    storage::NewCapture c;
    c.batch = "evening";
    c.object = name;
    c.manifest_sha256 = Blob("manifest of " + name);
    c.files = {{"view0_light0.png", Blob("frame of " + name)}};
    c.priority = 5;
    c.train_material = train_material;
    c.train_family = train_material.empty() ? "" : "fabric";
    const storage::CaptureIds ids = store_->AddCapture(c);
    google::protobuf::RepeatedPtrField<CaptureFile> files;
    CaptureFile* f = files.Add();
    f->set_name(c.files[0].name);
    f->set_sha256(c.files[0].sha256);
    planner_->PlanCapture(ids.object_id, ids.capture_id, c.manifest_sha256, files, c.priority);
    return ids.object_id;
  }

  // Leases the object's next task of `kind`, completes it with `output` and
  // plans what follows (as the coordinator does with a RESULT).
  int Finish(int64_t object, const std::string& kind, const google::protobuf::Message& output,
             std::string* input = nullptr) {
    std::optional<storage::ClaimedTask> t = store_->ClaimTask("w/1", 0, 60000, {kind});
    if (!t) throw std::runtime_error("no " + kind + " task to run");
    EXPECT_EQ(t->object_id, object);
    if (input) *input = t->input;
    const std::string bytes = output.SerializeAsString();
    EXPECT_TRUE(store_->CompleteTask(t->id, t->attempt, bytes, 1));
    return planner_->After(object, t->id, kind, t->input, bytes);
  }

  std::map<std::string, int> Kinds(int64_t object) {
    std::map<std::string, int> kinds;
    for (const storage::TaskInfo& t : store_->ObjectTasks(object)) ++kinds[t.kind];
    return kinds;
  }

  // Geometry and both views' segmentations done: the segment-cloud is next.
  std::string ThroughViews(int64_t object) {
    GeometryOutput g;
    g.set_dataset_sha256(Blob("dataset"));
    g.set_points(3);
    g.set_views(2);
    EXPECT_EQ(Finish(object, "geometry", g), 2);
    for (uint32_t v = 0; v < 2; ++v) {
      SegmentViewOutput out;
      out.set_view(v);
      out.set_segmentation_sha256(Blob("segmentation " + std::to_string(v)));
      out.set_labels_sha256(Blob("labels " + std::to_string(v)));
      out.set_mean_sha256(Blob("mean " + std::to_string(v)));
      std::optional<storage::ClaimedTask> t = store_->ClaimTask("w/1", 0, 60000, {"segment-view"});
      EXPECT_TRUE(t);
      // Claimed in id order: the task of view v.
      EXPECT_EQ(Parse<SegmentViewInput>(t->input).view(), v);
      EXPECT_TRUE(store_->CompleteTask(t->id, t->attempt, out.SerializeAsString(), 1));
      EXPECT_EQ(planner_->After(object, t->id, "segment-view", t->input, out.SerializeAsString()), v == 1 ? 1 : 0);
    }
    return g.dataset_sha256();
  }

  SegmentCloudOutput TwoRegions() {
    SegmentCloudOutput out;
    out.set_segmentation_sha256(Blob("merged"));
    out.set_method("image-segments");
    out.set_segments_before_hac(3);
    out.set_segments_after_hac(2);
    RegionRef* big = out.add_regions();
    big->set_id(1);
    big->set_points(200);
    big->set_observations(4000);
    big->set_observations_sha256(Blob("observations of region 1"));
    RegionRef* small = out.add_regions();
    small->set_id(2);
    small->set_points(10);
    small->mutable_unfitted()->set_id(2);
    small->mutable_unfitted()->set_points(10);
    small->mutable_unfitted()->mutable_classification()->set_status("unknown");
    return out;
  }

  template <typename M>
  static M Parse(const std::string& bytes) {
    M m;
    EXPECT_TRUE(m.ParseFromString(bytes));
    return m;
  }

  testing::TempDir dir_;
  std::unique_ptr<storage::JobStore> store_;
  std::unique_ptr<storage::BlobStore> blobs_;
  std::unique_ptr<Planner> planner_;
};

TEST_F(PlannerTest, EachStageIsPlannedOnceWhenTheOneBeforeIsDoneAndTheResultsAreStored) {
  store_->Training().AddMaterial("sandstone", "stone", "test");
  const int64_t object = Capture("vase");
  EXPECT_EQ(Kinds(object), (std::map<std::string, int>{{"geometry", 1}}));
  ThroughViews(object);
  EXPECT_EQ(*store_->ObjectState(object), "ACTIVE");  // between stages too
  EXPECT_EQ(Kinds(object)["segment-cloud"], 1);

  std::string fit_input;
  EXPECT_EQ(Finish(object, "segment-cloud", TwoRegions()), 1);  // region 2 is below the size rule
  FitRegionOutput fit;
  fit.mutable_region()->set_id(1);
  fit.mutable_region()->set_points(200);
  fit.mutable_region()->set_fitted(true);
  fit.mutable_region()->mutable_classification()->set_status("known");
  fit.mutable_region()->mutable_classification()->set_material("sandstone");
  EXPECT_EQ(Finish(object, "fit-region", fit, &fit_input), 1);
  // The training set's snapshot, as a stored blob.
  const auto in = Parse<FitRegionInput>(fit_input);
  EXPECT_EQ(in.training_sha256(), blobs_->Put(store_->Training().LoadTrainingSet().SerializeAsString()));
  EXPECT_FALSE(in.train());

  // The map's input: both regions in id order, the views' pictures in view order.
  const std::vector<storage::TaskInfo> tasks = store_->ObjectTasks(object);
  const auto map_input = Parse<MaterialMapInput>(tasks.back().input);
  ASSERT_EQ(tasks.back().kind, "material-map");
  ASSERT_EQ(map_input.regions_size(), 2);
  EXPECT_EQ(map_input.regions(0).classification().material(), "sandstone");
  EXPECT_EQ(map_input.regions(1).points(), 10u);
  EXPECT_EQ(map_input.training_sha256(), in.training_sha256());
  ASSERT_EQ(map_input.mean_sha256_size(), 2);
  EXPECT_EQ(map_input.mean_sha256(1), blobs_->Put("mean 1"));

  MaterialMap map;
  map.set_method("image-segments");
  for (uint32_t r : {1u, 1u, 2u}) map.add_point_region(r);
  *map.add_regions() = map_input.regions(0);
  *map.add_regions() = map_input.regions(1);
  MaterialMapOutput out;
  out.set_map_sha256(Blob(map.SerializeAsString()));
  out.set_ply_sha256(Blob("ply"));
  out.add_picture_sha256(Blob("picture 0"));
  out.add_picture_sha256(Blob("picture 1"));
  EXPECT_EQ(Finish(object, "material-map", out), 0);
  EXPECT_EQ(*store_->ObjectState(object), "DONE");
  // Each stage once: a result accepted again plans nothing more.
  const std::vector<storage::TaskInfo> all = store_->ObjectTasks(object);
  for (const storage::TaskInfo& t : all) {
    EXPECT_EQ(planner_->After(object, t.id, t.kind, t.input, t.output), 0) << t.kind;
  }
  EXPECT_EQ(Kinds(object), (std::map<std::string, int>{{"geometry", 1},
                                                       {"segment-view", 2},
                                                       {"segment-cloud", 1},
                                                       {"fit-region", 1},
                                                       {"material-map", 1}}));

  storage::ResultsReader reader(dir_.path() + "/matscan.db");
  const std::optional<storage::StoredObject> stored = reader.FindObject("vase");
  ASSERT_TRUE(stored && stored->has_result);
  EXPECT_EQ(stored->points, 3);
  EXPECT_EQ(stored->pictures.size(), 2u);
  const std::vector<storage::RegionRow> regions = reader.Regions(object);
  ASSERT_EQ(regions.size(), 2u);
  EXPECT_EQ(regions[0].material, "sandstone");
  EXPECT_EQ(regions[1].material, "unknown");
}

TEST_F(PlannerTest, ABadOutputIsTheFaultOfTheTaskThatMadeIt) {
  const int64_t object = Capture("vase");
  GeometryOutput g;
  g.set_dataset_sha256("not a SHA-256");
  g.set_views(2);
  EXPECT_THROW(Finish(object, "geometry", g), PlanError);

  const int64_t other = Capture("bowl");
  ThroughViews(other);
  SegmentCloudOutput cloud = TwoRegions();
  // Two regions to fit, so that the bad output is not the stage's last.
  cloud.mutable_regions(1)->clear_unfitted();
  cloud.mutable_regions(1)->set_observations_sha256(Blob("observations of region 2"));
  EXPECT_EQ(Finish(other, "segment-cloud", cloud), 2);
  FitRegionOutput fit;
  fit.mutable_region()->set_id(1);
  fit.mutable_region()->set_points(199);  // the task's region has 200
  fit.mutable_region()->mutable_classification()->set_status("known");
  EXPECT_THROW(Finish(other, "fit-region", fit), PlanError);
  fit.mutable_region()->set_points(10);
  fit.mutable_region()->set_id(1);  // the task's region is 2
  EXPECT_THROW(Finish(other, "fit-region", fit), PlanError);

  // A view's output naming another view.
  const int64_t third = Capture("cup");
  GeometryOutput g3;
  g3.set_dataset_sha256(Blob("dataset"));
  g3.set_views(2);
  EXPECT_EQ(Finish(third, "geometry", g3), 2);
  SegmentViewOutput wrong;
  wrong.set_view(1);  // the first task is view 0's
  wrong.set_segmentation_sha256(Blob("s"));
  wrong.set_labels_sha256(Blob("l"));
  wrong.set_mean_sha256(Blob("m"));
  EXPECT_THROW(Finish(third, "segment-view", wrong), PlanError);
}

// A blob the coordinator lost (e.g. in a crash before it was durable) is no
// fault of the task: BlobMissing, which the coordinator retries.
TEST_F(PlannerTest, AnOutputNamingABlobTheCoordinatorLacksIsNotTheTasksFault) {
  const int64_t object = Capture("vase");
  GeometryOutput g;
  g.set_dataset_sha256(std::string(64, 'a'));  // well formed, never stored
  g.set_views(2);
  try {
    Finish(object, "geometry", g);
    ADD_FAILURE() << "no exception";
  } catch (const PlanError& e) {
    ADD_FAILURE() << "blamed on the task: " << e.what();
  } catch (const BlobMissing& e) {
    EXPECT_NE(std::string(e.what()).find(std::string(64, 'a')), std::string::npos) << e.what();
  }
  EXPECT_EQ(Kinds(object).count("segment-view"), 0u) << "planned on a missing blob";
}

TEST_F(PlannerTest, AMapWithAnUnknownStatusIsRefusedBeforeAnythingIsStored) {
  const int64_t object = Capture("vase");
  ThroughViews(object);
  SegmentCloudOutput cloud = TwoRegions();
  cloud.mutable_regions()->RemoveLast();
  EXPECT_EQ(Finish(object, "segment-cloud", cloud), 1);
  FitRegionOutput fit;
  fit.mutable_region()->set_id(1);
  fit.mutable_region()->set_points(200);
  fit.mutable_region()->mutable_classification()->set_status("unknown");
  EXPECT_EQ(Finish(object, "fit-region", fit), 1);
  MaterialMap map;
  map.add_point_region(1);
  MapRegion* r = map.add_regions();
  r->set_id(1);
  r->mutable_classification()->set_status("maybe");
  MaterialMapOutput out;
  out.set_map_sha256(Blob(map.SerializeAsString()));
  out.set_ply_sha256(Blob("ply"));
  out.add_picture_sha256(Blob("p0"));
  out.add_picture_sha256(Blob("p1"));
  EXPECT_THROW(Finish(object, "material-map", out), PlanError);
  storage::ResultsReader reader(dir_.path() + "/matscan.db");
  EXPECT_FALSE(reader.FindObject("vase")->has_result);
}

TEST_F(PlannerTest, ATrainingScanFitsItsLargestRegionAndAddsTheSample) {
  const int64_t object = Capture("swatch", "felt");
  ThroughViews(object);
  std::string input;
  EXPECT_EQ(Finish(object, "segment-cloud", TwoRegions()), 1);
  FitRegionOutput fit;
  fit.mutable_region()->set_id(1);
  fit.mutable_region()->set_points(200);
  fit.mutable_sample()->mutable_signature()->mutable_diffuse_color()->set_r(0.2f);
  fit.mutable_sample()->set_observations(4000);
  EXPECT_EQ(Finish(object, "fit-region", fit, &input), 0);
  EXPECT_TRUE(Parse<FitRegionInput>(input).train());
  EXPECT_EQ(Parse<FitRegionInput>(input).region().id(), 1u);
  EXPECT_EQ(*store_->ObjectState(object), "DONE");
  EXPECT_EQ(Kinds(object).count("material-map"), 0u);
  const std::optional<storage::MaterialInfo> felt = store_->Training().FindMaterial("felt");
  ASSERT_TRUE(felt);
  EXPECT_EQ(felt->family, "fabric");
  EXPECT_EQ(felt->num_samples, 1);
  // A training scan's fit without its sample is refused.
  const int64_t again = Capture("swatch 2", "felt");
  ThroughViews(again);
  EXPECT_EQ(Finish(again, "segment-cloud", TwoRegions()), 1);
  fit.clear_sample();
  EXPECT_THROW(Finish(again, "fit-region", fit), PlanError);
}

}  // namespace
}  // namespace matscan::coordinator
