#include "proto/message_io.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>

#include "observations.pb.h"
#include "signature.pb.h"

namespace matscan {
namespace {

std::string TempPath(const std::string& extension) {
  return "/tmp/matscan_io_test_" + std::to_string(::getpid()) + extension;
}

Signature Example() {
  Signature s;
  s.mutable_specular_color()->set_r(0.5);
  s.mutable_diffuse_color()->set_g(0.25);
  Lobe* l = s.add_lobes();
  l->set_cxy(-1);
  l->set_cz(1);
  l->set_n(30);
  s.mutable_diffuse()->set_cd(1);
  return s;
}

TEST(MessageIo, RoundTripsEveryFormat) {
  for (const char* ext : {".pb", ".json", ".txtpb", ".textproto", ".pbtxt"}) {
    const std::string path = TempPath(ext);
    WriteMessage(path, Example());
    Signature back;
    ReadMessage(path, &back);
    EXPECT_EQ(back.SerializeAsString(), Example().SerializeAsString()) << ext;
    std::remove(path.c_str());
  }
}

TEST(MessageIo, JsonKeepsProtoFieldNames) {
  const std::string json = ToJson(Example());
  EXPECT_NE(json.find("\"specular_color\""), std::string::npos) << json;
  EXPECT_NE(json.find("\"diffuse_color\""), std::string::npos);
  EXPECT_EQ(json.find("specularColor"), std::string::npos);
  // Other tools may write camelCase: both spellings parse.
  Signature s;
  FromJson(R"({"specularColor": {"r": 0.5}})", &s, "inline");
  EXPECT_EQ(s.specular_color().r(), 0.5);
}

TEST(MessageIo, BadFilesGiveOneLineErrorsNamingTheFile) {
  auto error_of = [](const std::string& path) {
    Signature s;
    try {
      ReadMessage(path, &s);
    } catch (const MessageIoError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const std::string missing = TempPath("_missing.pb");
  EXPECT_NE(error_of(missing).find(missing), std::string::npos);
  EXPECT_NE(error_of(missing).find("cannot open"), std::string::npos);

  const std::string empty = TempPath("_empty.pb");
  std::ofstream(empty).close();
  EXPECT_NE(error_of(empty).find("empty"), std::string::npos);

  const std::string truncated = TempPath("_trunc.pb");
  const std::string bytes = Example().SerializeAsString();
  std::ofstream(truncated, std::ios::binary) << bytes.substr(0, bytes.size() - 3);
  EXPECT_NE(error_of(truncated).find("truncated or corrupt"), std::string::npos) << error_of(truncated);

  // A file of another message type (observations read as a signature).
  const std::string wrong = TempPath("_wrong.pb");
  RegionObservations obs;
  Observation* o = obs.add_observations();
  o->mutable_light()->set_z(1);
  o->set_irradiance(2);
  WriteMessage(wrong, obs);
  EXPECT_NE(error_of(wrong).find("unknown field"), std::string::npos) << error_of(wrong);

  const std::string bad_json = TempPath("_bad.json");
  std::ofstream(bad_json) << "{\"specular_color\": {\"r\": \"red\"}}";
  EXPECT_NE(error_of(bad_json).find("not a valid matscan.Signature JSON"), std::string::npos)
      << error_of(bad_json);

  const std::string wrong_json = TempPath("_wrong.json");
  std::ofstream(wrong_json) << "{\"observations\": []}";
  EXPECT_NE(error_of(wrong_json).find(wrong_json), std::string::npos);

  const std::string bad_text = TempPath("_bad.txtpb");
  std::ofstream(bad_text) << "specular_color { r: 1\n";
  EXPECT_NE(error_of(bad_text).find("line"), std::string::npos) << error_of(bad_text);

  EXPECT_NE(error_of("/tmp/x.yaml").find("unknown file type"), std::string::npos);
  for (const std::string& p : {empty, truncated, wrong, bad_json, wrong_json, bad_text}) {
    EXPECT_EQ(error_of(p).find('\n'), std::string::npos) << p;  // one line
    std::remove(p.c_str());
  }
}

TEST(MessageIo, WritesAtomically) {
  const std::string path = TempPath("_atomic.json");
  WriteMessage(path, Example());
  // Writing into a directory that does not exist fails cleanly and leaves no temporary.
  EXPECT_THROW(WriteMessage("/nonexistent_dir/x.json", Example()), MessageIoError);
  Signature back;
  ReadMessage(path, &back);
  EXPECT_EQ(back.lobes(0).n(), 30);
  std::remove(path.c_str());
}

}  // namespace
}  // namespace matscan
