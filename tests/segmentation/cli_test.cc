// `matscan segment` and `matscan cluster` as a user runs them: the real
// binary on images written to a temporary directory. Every bad input must
// give a one-line error naming the file and the problem, exit 1 or 2.

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "worker/segmentation/image_io.h"
#include "worker/segmentation/synthetic.h"

namespace matscan::segmentation {
namespace {

namespace fs = std::filesystem;

struct Outcome {
  int code = -1;
  std::string out, err;
};

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("matscan_cli_seg_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_ / "stack");
    const SyntheticStack s = RenderSyntheticStack({.width = 120, .height = 80, .images = 4, .facets = 10});
    for (size_t i = 0; i < s.images.size(); ++i) {
      WriteRgbImage(Path("stack/img" + std::to_string(i) + ".png"), s.images[i]);
    }
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  Outcome Run(const std::string& args) const {
    const std::string out = Path("stdout.txt"), err = Path("stderr.txt");
    const std::string cmd = std::string(MATSCAN_BINARY) + " " + args + " >" + out + " 2>" + err;
    const int status = std::system(cmd.c_str());
    Outcome o;
    o.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    auto slurp = [](const std::string& p) {
      std::ifstream f(p);
      std::stringstream ss;
      ss << f.rdbuf();
      return ss.str();
    };
    o.out = slurp(out);
    o.err = slurp(err);
    return o;
  }

  // A failure: the exit code, one line on stderr, naming `what`.
  void ExpectError(const std::string& args, int code, const std::string& what) const {
    const Outcome o = Run(args);
    EXPECT_EQ(o.code, code) << args << "\n" << o.err;
    EXPECT_NE(o.err.find(what), std::string::npos) << args << "\nstderr: " << o.err;
    EXPECT_EQ(std::count(o.err.begin(), o.err.end(), '\n'), 1) << o.err;
  }

  std::string Stack() const { return "--images " + Path("stack/img0.png") + " " + Path("stack/img1.png") + " " +
                                     Path("stack/img2.png") + " " + Path("stack/img3.png"); }

  fs::path dir_;
};

TEST_F(CliTest, SegmentThenClusterWithPictures) {
  Outcome o = Run("segment --dir " + Path("stack") + " --out " + Path("labels.png") + " --viz " + Path("viz") +
                  " --json");
  ASSERT_EQ(o.code, 0) << o.err;
  EXPECT_NE(o.out.find("\"regions\": "), std::string::npos) << o.out;
  EXPECT_NE(o.out.find("\"sizes\": ["), std::string::npos);
  EXPECT_NE(o.out.find("\"sort_seconds\""), std::string::npos);
  const cv::Mat labels = cv::imread(Path("labels.png"), cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(labels.empty());
  EXPECT_EQ(labels.depth(), CV_16U);
  EXPECT_EQ(labels.channels(), 1);
  double lo = 0, hi = 0;
  cv::minMaxLoc(labels, &lo, &hi);
  EXPECT_EQ(lo, 1);  // no mask: every pixel in a region, ids from 1
  for (const char* f : {"fig4-3.png", "regions_average.png", "regions_random.png", "mean_image.png"}) {
    EXPECT_TRUE(fs::exists(dir_ / "viz" / f)) << f;
  }

  o = Run("cluster --labels " + Path("labels.png") + " --dir " + Path("stack") + " --out " + Path("merged.png") +
          " --viz " + Path("viz") + " --json");
  ASSERT_EQ(o.code, 0) << o.err;
  EXPECT_NE(o.out.find("\"regions_before\": " + std::to_string(int(hi))), std::string::npos) << o.out;
  EXPECT_NE(o.out.find("\"regions_after\": "), std::string::npos);
  EXPECT_NE(o.out.find("\"cluster_of_label\": {\"1\": 1"), std::string::npos) << o.out;
  EXPECT_NE(o.out.find("\"linkage\": \"complete\""), std::string::npos);
  EXPECT_NE(o.out.find("\"threshold\": 0.9"), std::string::npos);
  const cv::Mat merged = cv::imread(Path("merged.png"), cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(merged.empty());
  EXPECT_EQ(merged.depth(), CV_16U);
  double mhi = 0;
  cv::minMaxLoc(merged, nullptr, &mhi);
  EXPECT_LE(mhi, hi);
  for (const char* f : {"strips_before.png", "strips_after.png", "fig5-4.png", "fig5-7.png"}) {
    EXPECT_TRUE(fs::exists(dir_ / "viz" / f)) << f;
  }
  // Plain text too.
  o = Run("cluster --labels " + Path("labels.png") + " " + Stack() + " --linkage centroid --distance ssd");
  ASSERT_EQ(o.code, 0) << o.err;
  EXPECT_NE(o.out.find("clustered "), std::string::npos);
}

TEST_F(CliTest, SegmentWithMaskSkippingAndEveryMetric) {
  cv::Mat mask(80, 120, CV_8UC1, cv::Scalar(0));
  mask(cv::Rect(20, 10, 60, 50)).setTo(cv::Scalar(255));
  cv::imwrite(Path("mask.png"), mask);
  for (const char* m : {"mean", "median", "max"}) {
    const Outcome o = Run("segment " + Stack() + " --metric " + m + " --skip-dark 10 --skip-bright 250 --bilateral" +
                          " --mask " + Path("mask.png") + " --out " + Path("l.png"));
    ASSERT_EQ(o.code, 0) << o.err;
    const cv::Mat labels = cv::imread(Path("l.png"), cv::IMREAD_UNCHANGED);
    EXPECT_EQ(labels.at<uint16_t>(0, 0), 0);    // outside the mask
    EXPECT_NE(labels.at<uint16_t>(30, 40), 0);  // inside
  }
}

TEST_F(CliTest, HelpExplainsTheThreshold) {
  Outcome o = Run("cluster --help");
  EXPECT_EQ(o.code, 0);
  EXPECT_NE(o.out.find("SIMILARITY"), std::string::npos);
  EXPECT_NE(o.out.find("1 - d / 3"), std::string::npos);
  o = Run("segment --help");
  EXPECT_EQ(o.code, 0);
  EXPECT_NE(o.out.find("--skip-dark"), std::string::npos);
  o = Run("help");
  EXPECT_NE(o.out.find("segment"), std::string::npos);
  EXPECT_NE(o.out.find("cluster"), std::string::npos);
}

TEST_F(CliTest, BadUsageExitsTwo) {
  ExpectError("segment --out " + Path("l.png"), 2, "no images");
  ExpectError("segment " + Stack() + " --dir " + Path("stack") + " --out " + Path("l.png"), 2, "not both");
  ExpectError("segment " + Stack() + " --k 0 --out " + Path("l.png"), 2, "--k must be > 0");
  ExpectError("segment " + Stack() + " --k -3 --out " + Path("l.png"), 2, "--k must be > 0");
  ExpectError("segment " + Stack() + " --k ten --out " + Path("l.png"), 2, "'ten' is not a number");
  ExpectError("segment " + Stack() + " --metric mode --out " + Path("l.png"), 2, "--metric");
  ExpectError("segment " + Stack() + " --skip-dark 300 --out " + Path("l.png"), 2, "--skip-dark");
  ExpectError("segment " + Stack(), 2, "--out is required");
  ExpectError("segment " + Stack() + " --out " + Path("l.png") + " --colour", 2, "unknown flag --colour");
  ExpectError("cluster --dir " + Path("stack"), 2, "--labels is required");
  ExpectError("cluster --labels x.png --dir " + Path("stack") + " --threshold 1.5", 2, "similarity in [0, 1]");
  ExpectError("cluster --labels x.png --dir " + Path("stack") + " --linkage single", 2, "--linkage");
  ExpectError("cluster --labels x.png --dir " + Path("stack") + " --distance l1", 2, "--distance");
}

TEST_F(CliTest, BadFilesExitOneNamingTheFile) {
  const std::string out = " --out " + Path("l.png");
  // A missing file, an empty directory.
  ExpectError("segment --images " + Path("nope.png") + out, 1, Path("nope.png") + ": no such file");
  fs::create_directories(dir_ / "empty");
  ExpectError("segment --dir " + Path("empty") + out, 1, Path("empty") + ": holds no images");
  // Different sizes.
  cv::imwrite(Path("small.png"), cv::Mat(40, 60, CV_8UC3, cv::Scalar(1, 2, 3)));
  ExpectError("segment --images " + Path("stack/img0.png") + " " + Path("small.png") + out, 1,
              Path("small.png") + ": is 60x40, but " + Path("stack/img0.png") + " is 120x80");
  // Grayscale, 16-bit, alpha.
  cv::imwrite(Path("grey.png"), cv::Mat(80, 120, CV_8UC1, cv::Scalar(9)));
  ExpectError("segment --images " + Path("grey.png") + out, 1, Path("grey.png") + ": is grayscale");
  cv::imwrite(Path("deep.png"), cv::Mat(80, 120, CV_16UC3, cv::Scalar(900, 9, 9)));
  ExpectError("segment --images " + Path("deep.png") + out, 1, Path("deep.png") + ": is 16-bit");
  cv::imwrite(Path("alpha.png"), cv::Mat(80, 120, CV_8UC4, cv::Scalar(9, 9, 9, 255)));
  ExpectError("segment --images " + Path("alpha.png") + out, 1, Path("alpha.png") + ": has an alpha channel");
  // A corrupt PNG: a valid one cut in half, and one that is text.
  {
    std::ifstream in(Path("stack/img0.png"), std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), {});
    std::ofstream(Path("cut.png"), std::ios::binary) << bytes.substr(0, bytes.size() / 2);
    std::ofstream(Path("text.png")) << "not a png\n";
    bytes[bytes.size() / 2] = static_cast<char>(bytes[bytes.size() / 2] ^ 0x5a);
    std::ofstream(Path("flipped.png"), std::ios::binary) << bytes;
  }
  ExpectError("segment --images " + Path("flipped.png") + out, 1, Path("flipped.png") + ": cannot be decoded (corrupt PNG");
  ExpectError("segment --images " + Path("cut.png") + out, 1, Path("cut.png") + ": cannot be decoded");
  ExpectError("segment --images " + Path("text.png") + out, 1, Path("text.png") + ": cannot be decoded");
  // A mask of the wrong size.
  cv::imwrite(Path("mask.png"), cv::Mat(10, 10, CV_8UC1, cv::Scalar(255)));
  ExpectError("segment " + Stack() + " --mask " + Path("mask.png") + out, 1,
              Path("mask.png") + ": the mask is 10x10, the images are 120x80");
  // An output that cannot be written.
  ExpectError("segment " + Stack() + " --out " + Path("no/such/dir/l.png"), 1, "cannot be written");
}

TEST_F(CliTest, LabelsThatDoNotMatchTheImagesExitOne) {
  cv::imwrite(Path("small_labels.png"), cv::Mat(40, 60, CV_16UC1, cv::Scalar(1)));
  ExpectError("cluster --labels " + Path("small_labels.png") + " " + Stack(), 1,
              Path("small_labels.png") + ": the labels are 60x40, the images");
  cv::imwrite(Path("rgb_labels.png"), cv::Mat(80, 120, CV_8UC3, cv::Scalar(1, 1, 1)));
  ExpectError("cluster --labels " + Path("rgb_labels.png") + " " + Stack(), 1,
              Path("rgb_labels.png") + ": is not a 16-bit single-channel label image");
  cv::imwrite(Path("zero_labels.png"), cv::Mat(80, 120, CV_16UC1, cv::Scalar(0)));
  ExpectError("cluster --labels " + Path("zero_labels.png") + " " + Stack(), 1, "has no regions");
  ExpectError("cluster --labels " + Path("none.png") + " " + Stack(), 1, Path("none.png") + ": no such file");
}

}  // namespace
}  // namespace matscan::segmentation
