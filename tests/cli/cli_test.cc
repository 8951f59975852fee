// The matscan CLI as a user runs it: real binary, real files, real database.

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>

#include "proto/message_io.h"
#include "tests/cli/run.h"
#include "worker/reflectance/synthetic.h"
#include "worker/training/training_set.h"

namespace matscan {
namespace {

using testing::Lines;
using testing::Matscan;

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = "/tmp/matscan_cli_test_" + std::to_string(::getpid());
    ASSERT_EQ(std::system(("mkdir -p " + dir_).c_str()), 0);
    db_ = dir_ + "/t.db";
  }
  void TearDown() override { std::system(("rm -rf " + dir_).c_str()); }

  // A capture of a default material, written as `name`.
  std::string Swatch(const std::string& material, const std::string& name, uint64_t seed = 3) {
    for (const Material& m : DefaultTrainingSet().materials()) {
      if (m.name() != material) continue;
      SwatchCaptureOptions capture;
      capture.seed = seed;
      const std::string path = dir_ + "/" + name;
      WriteMessage(path, SimulateSwatchCapture(m.samples(0).signature(), RADIOMETRIC, capture));
      return path;
    }
    ADD_FAILURE() << "no material " << material;
    return "";
  }
  std::string Write(const std::string& name, const std::string& bytes) {
    const std::string path = dir_ + "/" + name;
    std::ofstream(path, std::ios::binary) << bytes;
    return path;
  }

  std::string dir_, db_;
};

TEST_F(Cli, UsageAndHelp) {
  EXPECT_EQ(Matscan("").code, 2);
  const auto help = Matscan("help");
  EXPECT_EQ(help.code, 0);
  EXPECT_NE(help.out.find("fit"), std::string::npos);
  EXPECT_NE(help.out.find("examples"), std::string::npos);
  for (const char* command : {"fit", "classify", "train", "demo"}) {
    const auto r = Matscan(std::string(command) + " --help");
    EXPECT_EQ(r.code, 0) << command;
    EXPECT_NE(r.out.find("usage: matscan"), std::string::npos) << command;
    EXPECT_NE(r.out.find("example"), std::string::npos) << command;
  }
  const auto unknown = Matscan("frobnicate");
  EXPECT_EQ(unknown.code, 2);
  EXPECT_NE(unknown.err.find("unknown command"), std::string::npos);
}

TEST_F(Cli, FitPrintsSignatureAndReport) {
  const std::string obs = Swatch("wood", "wood.pb");
  const auto r = Matscan("fit --observations " + obs);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("fit: converged"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("specular colour"), std::string::npos);
  EXPECT_NE(r.out.find("shadowed"), std::string::npos);

  const std::string sig = dir_ + "/wood_sig.json";
  const auto j = Matscan("fit --observations " + obs + " --json --out " + sig);
  ASSERT_EQ(j.code, 0) << j.err;
  EXPECT_NE(j.out.find("\"observations_used\""), std::string::npos);
  EXPECT_NE(j.out.find("\"specular_color\""), std::string::npos);
  Signature written;
  ReadMessage(sig, &written);
  EXPECT_EQ(written.lobes_size(), 3);

  // JSON observations work as well as binary ones.
  RegionObservations o;
  ReadMessage(obs, &o);
  WriteMessage(dir_ + "/wood.json", o);
  EXPECT_EQ(Matscan("fit --observations " + dir_ + "/wood.json --model radiometric").code, 0);
}

TEST_F(Cli, BadInputGivesOneLineErrorsAndExitCodes) {
  struct Case {
    std::string args;
    int code;
    std::string expect;
  };
  const std::string valid = Swatch("cotton", "c.pb");
  const std::string bytes = testing::Slurp(valid);
  const std::string sig_as_obs = dir_ + "/sig.pb";
  WriteMessage(sig_as_obs, DefaultTrainingSet().materials(0).samples(0).signature());
  const std::vector<Case> cases = {
      {"fit", 2, "--observations is required"},
      {"fit --observations " + valid + " --bogus", 2, "unknown flag --bogus"},
      {"fit --observations " + valid + " --model lambert", 2, "--model must be"},
      {"fit --observations " + valid + " --lobes 9", 2, "num_lobes"},
      {"fit --observations " + dir_ + "/missing.pb", 1, "missing.pb: cannot open"},
      {"fit --observations " + Write("empty.pb", ""), 1, "empty.pb: file is empty"},
      {"fit --observations " + Write("trunc.pb", bytes.substr(0, bytes.size() / 2 + 1)), 1, "trunc.pb"},
      {"fit --observations " + Write("bad.json", "{\"observations\": 3}"), 1, "bad.json: not a valid"},
      {"fit --observations " + Write("x.csv", "1,2,3"), 1, "unknown file type"},
      {"classify --signature " + Write("neg.json", "{\"diffuse_color\": {\"r\": -1}}"), 1,
       "neg.json: diffuse_color has a negative channel"},
      {"classify --signature a.json --observations b.pb", 2, "exactly one"},
      {"train frobnicate", 2, "unknown train command"},
      {"fit --observations " + Write("one.json", "{\"observations\": [{\"light\": {\"z\": 1}, \"view\": {\"z\": 1}, \"color\": {\"r\": 0.5}, \"irradiance\": 1}]}"),
       1, "insufficient_data"},
  };
  for (const Case& c : cases) {
    const auto r = Matscan(c.args);
    EXPECT_EQ(r.code, c.code) << c.args << "\n" << r.err;
    EXPECT_NE(r.err.find(c.expect), std::string::npos) << c.args << "\nstderr: " << r.err;
    EXPECT_EQ(Lines(r.err), 1) << c.args << "\nstderr: " << r.err;
  }
  // A truncated file that still parses as a prefix is still caught: a wrong-typed one.
  const auto wrong = Matscan("fit --observations " + sig_as_obs);
  EXPECT_EQ(wrong.code, 1);
  EXPECT_NE(wrong.err.find("sig.pb"), std::string::npos) << wrong.err;
}

TEST_F(Cli, TrainAndClassify) {
  const std::string db = " --db " + db_;
  const auto empty = Matscan("classify --observations " + Swatch("wool", "w.pb") + db);
  EXPECT_EQ(empty.code, 1);
  EXPECT_NE(empty.err.find("training set is empty"), std::string::npos) << empty.err;

  ASSERT_EQ(Matscan("train import --default" + db).code, 0);
  const auto list = Matscan("train list" + db);
  ASSERT_EQ(list.code, 0);
  EXPECT_EQ(Lines(list.out), 14) << list.out;  // header + 13 materials
  EXPECT_NE(list.out.find("faux suede"), std::string::npos);
  // Importing again conflicts and changes nothing.
  const auto again = Matscan("train import --default" + db);
  EXPECT_EQ(again.code, 1);
  EXPECT_NE(again.err.find("already exists"), std::string::npos);

  const auto wool = Matscan("classify --observations " + dir_ + "/w.pb" + db);
  ASSERT_EQ(wool.code, 0) << wool.err;
  EXPECT_EQ(wool.out.rfind("wool (known)", 0), 0u) << wool.out;
  const auto json = Matscan("classify --observations " + dir_ + "/w.pb --json" + db);
  EXPECT_NE(json.out.find("\"status\": \"known\""), std::string::npos) << json.out;
  EXPECT_NE(json.out.find("\"confidence\""), std::string::npos);

  // A new material trained from a capture, then removed.
  const std::string velvet2 = Swatch("velvet", "v2.pb", 77);
  const auto add = Matscan("train add --name \"velvet 2\" --family fabric --observations " + velvet2 + db);
  ASSERT_EQ(add.code, 0) << add.err;
  EXPECT_NE(Matscan("train list" + db).out.find("velvet 2"), std::string::npos);
  EXPECT_EQ(Matscan("train remove --name \"velvet 2\"" + db).code, 0);
  EXPECT_EQ(Matscan("train remove --name \"velvet 2\"" + db).code, 1);

  // Export, then import into a fresh database: the same training set.
  const std::string exported = dir_ + "/set.json";
  ASSERT_EQ(Matscan("train export --out " + exported + db).code, 0);
  ASSERT_EQ(Matscan("train import --file " + exported + " --db " + dir_ + "/copy.db").code, 0);
  EXPECT_EQ(Matscan("train list --db " + dir_ + "/copy.db").out, list.out);
  // A bad import file is refused whole.
  const auto bad = Matscan("train import --mode replace --file " +
                           Write("bad_set.txtpb", "materials { name: \"wool\" samples { signature { lobes { n: -1 } } } }") + db);
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.err.find("wool"), std::string::npos) << bad.err;
  EXPECT_EQ(Matscan("train list" + db).out, list.out);
}

}  // namespace
}  // namespace matscan
