// matscan demo, the one-process main job: 100% of the held-out samples of the
// 13 materials classified correctly at 2% noise.

#include <gtest/gtest.h>
#include <unistd.h>

#include "tests/cli/run.h"

namespace matscan {
namespace {

TEST(Demo, ClassifiesEveryHeldOutSampleCorrectly) {
  const std::string db = "/tmp/matscan_demo_test_" + std::to_string(::getpid()) + ".db";
  const auto r = testing::Matscan("demo --db " + db);
  EXPECT_EQ(r.code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("accuracy: 13/13"), std::string::npos) << r.out;
  // Twice on the same database: the training set is replaced, not duplicated.
  const auto again = testing::Matscan("demo --db " + db + " --seed 2 --json");
  EXPECT_EQ(again.code, 0) << again.out;
  EXPECT_NE(again.out.find("\"correct\": 13"), std::string::npos) << again.out;
  const auto list = testing::Matscan("train list --db " + db);
  EXPECT_NE(list.out.find("wool"), std::string::npos);
  EXPECT_EQ(list.out.find("      2  "), std::string::npos) << list.out;  // one sample each
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((db + suffix).c_str());
}

}  // namespace
}  // namespace matscan
