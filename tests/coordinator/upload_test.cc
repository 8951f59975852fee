// Uploads and capture submission (proto/PROTOCOL.md §8, §9) against the real
// matscan-coordinator, including SIGKILLs of the coordinator mid-upload.

#include <gtest/gtest.h>

#include <fstream>
#include <random>
#include <thread>

#include "capture.pb.h"
#include "proto/message_io.h"
#include "storage/checksum.h"
#include "tests/child_process.h"
#include "tests/coordinator/coordinator_process.h"
#include "tests/coordinator/database_query.h"
#include "tests/coordinator/fake_capture.h"

namespace matscan::testing {
namespace {

using std::chrono::milliseconds;

uint64_t g_id = 1000;

BlobState Query(Peer& p, const std::string& sha, uint64_t size) {
  Envelope e;
  const uint64_t id = g_id++;
  e.mutable_blob_query()->set_request_id(id);
  e.mutable_blob_query()->set_sha256(sha);
  e.mutable_blob_query()->set_size(size);
  std::optional<Envelope> r = p.Request(e, id);
  if (!r || !r->has_blob_state())
    throw std::runtime_error("no BLOB_STATE: " + (r ? r->DebugString() : "nothing"));
  return r->blob_state();
}

Envelope Chunk(Peer& p, const std::string& sha, const std::string& bytes, uint64_t offset,
               size_t n) {
  Envelope e;
  const uint64_t id = g_id++;
  UploadChunk* c = e.mutable_upload_chunk();
  c->set_request_id(id);
  c->set_sha256(sha);
  c->set_size(bytes.size());
  c->set_offset(offset);
  c->set_data(bytes.substr(offset, n));
  std::optional<Envelope> r = p.Request(e, id);
  if (!r) throw std::runtime_error("no reply to a chunk");
  return *r;
}

// Uploads `bytes` completely in `chunk`-byte pieces from where the coordinator is.
void UploadAll(Peer& p, const std::string& bytes, size_t chunk) {
  const std::string sha = Sha256Hex(bytes);
  BlobState s = Query(p, sha, bytes.size());
  while (!s.stored()) {
    Envelope r = Chunk(p, sha, bytes, s.received(), chunk);
    ASSERT_TRUE(r.has_blob_state()) << r.DebugString();
    s = r.blob_state();
  }
}

Envelope SubmitDir(Peer& p, const std::string& dir, const std::string& batch = "night") {
  CaptureManifest m;
  ReadMessage(dir + "/capture.txtpb", &m);
  Envelope e;
  const uint64_t id = g_id++;
  Submit* s = e.mutable_submit();
  s->set_request_id(id);
  s->set_batch(batch);
  s->set_manifest(ReadFileToString(dir + "/capture.txtpb"));
  for (const CapturedFrame& f : m.frames()) {
    CaptureFile* cf = s->add_files();
    cf->set_name(f.file());
    cf->set_sha256(f.sha256());
    cf->set_size(std::filesystem::file_size(dir + "/" + f.file()));
  }
  std::optional<Envelope> r = p.Request(e, id);
  if (!r) throw std::runtime_error("no reply to SUBMIT");
  return *r;
}

class Upload : public ::testing::Test {
 protected:
  std::string data() const { return dir_.path() + "/data"; }
  std::string db() const { return data() + "/matscan.db"; }
  TempDir dir_;
};

// §8.1 §9.1 A coordinator SIGKILLed mid-upload keeps every chunk it
// answered; the upload resumes there; the capture is acknowledged once.
TEST_F(Upload, SigkillMidUploadResumesWhereTheAcknowledgedBytesEnd) {
  const std::string capture = MakeCapture(dir_.path(), "shoe-1", 2, 300000, 1);
  CaptureManifest m;
  ReadMessage(capture + "/capture.txtpb", &m);
  const std::string big = ReadFileToString(capture + "/" + m.frames(0).file());
  const std::string sha = Sha256Hex(big);
  auto coordinator = std::make_unique<CoordinatorProcess>(data(), std::vector<std::string>{});
  const std::string endpoint = coordinator->endpoint();
  uint64_t sent = 0;
  {
    Peer p(endpoint);
    EXPECT_EQ(Query(p, sha, big.size()).received(), 0u);
    for (int i = 0; i < 3; ++i) {
      Envelope r = Chunk(p, sha, big, sent, 50000);
      ASSERT_TRUE(r.has_blob_state());
      sent += 50000;
      EXPECT_EQ(r.blob_state().received(), sent);
      EXPECT_FALSE(r.blob_state().stored());
    }
  }
  EXPECT_EQ(coordinator->Kill(), 128 + SIGKILL);
  coordinator = std::make_unique<CoordinatorProcess>(data(), std::vector<std::string>{}, endpoint);
  Peer p(endpoint);
  const BlobState resumed = Query(p, sha, big.size());
  EXPECT_EQ(resumed.received(), sent) << "acknowledged chunks were lost";
  // A chunk at the wrong offset is not written; the reply says where to resume.
  Envelope wrong = Chunk(p, sha, big, 0, 1000);
  ASSERT_TRUE(wrong.has_blob_state());
  EXPECT_EQ(wrong.blob_state().received(), sent);
  UploadAll(p, big, 64000);
  // Submitting before the second file is stored names what is missing.
  Envelope early = SubmitDir(p, capture);
  ASSERT_TRUE(early.has_error()) << early.DebugString();
  EXPECT_EQ(early.error().code(), Error::MISSING_BLOBS);
  UploadAll(p, ReadFileToString(capture + "/" + m.frames(1).file()), 100000);
  Envelope ack = SubmitDir(p, capture);
  ASSERT_TRUE(ack.has_submit_ack()) << ack.DebugString();
  EXPECT_FALSE(ack.submit_ack().duplicate());
  EXPECT_EQ(ack.submit_ack().tasks_planned(), 1u);

  // Acknowledged means durable: SIGKILL right after the ack loses nothing.
  EXPECT_EQ(coordinator->Kill(), 128 + SIGKILL);
  EXPECT_EQ(QueryText(db(), "PRAGMA integrity_check"), "ok");
  EXPECT_EQ(QueryInt(db(), "SELECT count(*) FROM captures"), 1);
  EXPECT_EQ(QueryInt(db(), "SELECT count(*) FROM capture_files"), 2);
  EXPECT_EQ(
      QueryInt(db(), "SELECT count(*) FROM tasks WHERE kind = 'geometry' AND state = 'PENDING'"),
      1);
  EXPECT_EQ(ReadFileToString(data() + "/blobs/" + sha.substr(0, 2) + "/" + sha), big);

  // Uploaded twice = stored once.
  coordinator = std::make_unique<CoordinatorProcess>(data(), std::vector<std::string>{}, endpoint);
  Peer again(endpoint);
  EXPECT_TRUE(Query(again, sha, big.size()).stored());
  Envelope dup = SubmitDir(again, capture);
  ASSERT_TRUE(dup.has_submit_ack()) << dup.DebugString();
  EXPECT_TRUE(dup.submit_ack().duplicate());
  EXPECT_EQ(dup.submit_ack().capture_id(), ack.submit_ack().capture_id());
  EXPECT_EQ(dup.submit_ack().object_id(), ack.submit_ack().object_id());
  EXPECT_EQ(dup.submit_ack().tasks_planned(), 0u);
  EXPECT_EQ(coordinator->Terminate(), 0);
  EXPECT_EQ(QueryInt(db(), "SELECT count(*) FROM captures"), 1);
  EXPECT_EQ(QueryInt(db(), "SELECT count(*) FROM tasks"), 1);
}

// §8.1 A stored blob is durable (and recorded) before anything that names it
// is acknowledged, and at most about a second after it arrived. A blob file
// that no record names - what a power loss before that can leave, torn - is
// checked against its name before it is trusted, and uploaded again.
TEST_F(Upload, BlobsAreMadeDurableInGroupsAndATornFileIsUploadedAgain) {
  const std::string capture = MakeCapture(dir_.path(), "mug-7", 3, 20000, 4);
  CaptureManifest m;
  ReadMessage(capture + "/capture.txtpb", &m);
  auto coordinator = std::make_unique<CoordinatorProcess>(data(), std::vector<std::string>{});
  const std::string endpoint = coordinator->endpoint();
  const std::string first = ReadFileToString(capture + "/" + m.frames(0).file());
  const std::string sha = Sha256Hex(first);
  {
    Peer p(endpoint);
    UploadAll(p, first, 64000);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (QueryInt(db(), "SELECT count(*) FROM blobs WHERE sha256 = '" + sha + "'") == 0 &&
           std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(milliseconds(50));
    }
    EXPECT_EQ(QueryInt(db(), "SELECT count(*) FROM blobs WHERE sha256 = '" + sha + "'"), 1)
        << "a stored blob was not recorded (made durable) within seconds";
    for (int i = 1; i < m.frames_size(); ++i) {
      UploadAll(p, ReadFileToString(capture + "/" + m.frames(i).file()), 64000);
    }
    Envelope ack = SubmitDir(p, capture);
    ASSERT_TRUE(ack.has_submit_ack()) << ack.DebugString();
    // Replies follow the commit: every file of the capture is recorded now.
    EXPECT_EQ(QueryInt(db(), "SELECT count(*) FROM capture_files f JOIN blobs b ON b.sha256 = f.sha256"), 3);
  }
  EXPECT_EQ(coordinator->Kill(), 128 + SIGKILL);

  // A blob that arrived but was never recorded, torn: same size, other bytes.
  const std::string other = RandomBytes(30000, 99);
  const std::string other_sha = Sha256Hex(other);
  const std::string path = data() + "/blobs/" + other_sha.substr(0, 2) + "/" + other_sha;
  std::filesystem::create_directories(std::filesystem::path(path).parent_path());
  std::string torn = other;
  torn[100] ^= 1;
  WriteStringToFileAtomic(path, torn);
  coordinator = std::make_unique<CoordinatorProcess>(data(), std::vector<std::string>{}, endpoint);
  Peer p(endpoint);
  const BlobState s = Query(p, other_sha, other.size());
  EXPECT_FALSE(s.stored()) << "a torn file was trusted";
  EXPECT_EQ(s.received(), 0u);
  EXPECT_FALSE(std::filesystem::exists(path)) << "the torn file was kept";
  UploadAll(p, other, 64000);
  EXPECT_EQ(ReadFileToString(path), other);
  // One that arrived whole but unrecorded is verified and kept.
  EXPECT_TRUE(Query(p, sha, first.size()).stored());
  EXPECT_EQ(coordinator->Terminate(), 0);
}

// §8.1 Bytes that do not hash to their name are refused and start again.
TEST_F(Upload, BadChecksumIsRefusedAndStartsAgain) {
  CoordinatorProcess coordinator(data(), {});
  Peer p(coordinator.endpoint());
  const std::string bytes = RandomBytes(1000, 7);
  const std::string claimed = Sha256Hex("something else");
  Envelope e;
  UploadChunk* c = e.mutable_upload_chunk();
  c->set_request_id(5);
  c->set_sha256(claimed);
  c->set_size(bytes.size());
  c->set_data(bytes);
  std::optional<Envelope> r = p.Request(e, 5);
  ASSERT_TRUE(r && r->has_error()) << (r ? r->DebugString() : "nothing");
  EXPECT_EQ(r->error().code(), Error::BAD_CHECKSUM);
  const BlobState s = Query(p, claimed, bytes.size());
  EXPECT_FALSE(s.stored());
  EXPECT_EQ(s.received(), 0u);
  // An empty file cannot travel in a chunk: it is stored on its query.
  EXPECT_TRUE(Query(p, Sha256Hex(""), 0).stored());
}

// §8.6 A stored blob is fetched by ranges; an unknown one is NOT_FOUND.
TEST_F(Upload, FetchReadsStoredBlobsByRange) {
  CoordinatorProcess coordinator(data(), {});
  Peer p(coordinator.endpoint());
  const std::string bytes = RandomBytes(150000, 9);
  const std::string sha = Sha256Hex(bytes);
  UploadAll(p, bytes, 40000);
  std::string fetched;
  uint64_t size = 0;
  do {
    Envelope e;
    const uint64_t id = g_id++;
    e.mutable_blob_fetch()->set_request_id(id);
    e.mutable_blob_fetch()->set_sha256(sha);
    e.mutable_blob_fetch()->set_offset(fetched.size());
    e.mutable_blob_fetch()->set_length(64000);
    std::optional<Envelope> r = p.Request(e, id);
    ASSERT_TRUE(r && r->has_blob_data()) << (r ? r->DebugString() : "nothing");
    EXPECT_EQ(r->blob_data().offset(), fetched.size());
    size = r->blob_data().size();
    ASSERT_FALSE(r->blob_data().data().empty());
    fetched += r->blob_data().data();
  } while (fetched.size() < size);
  EXPECT_EQ(fetched, bytes);
  Envelope e;
  e.mutable_blob_fetch()->set_request_id(5);
  e.mutable_blob_fetch()->set_sha256(Sha256Hex("never stored"));
  e.mutable_blob_fetch()->set_length(10);
  std::optional<Envelope> r = p.Request(e, 5);
  ASSERT_TRUE(r && r->has_error());
  EXPECT_EQ(r->error().code(), Error::NOT_FOUND);
  e.mutable_blob_fetch()->set_sha256(sha);
  e.mutable_blob_fetch()->set_length(2 << 20);
  r = p.Request(e, 5);
  ASSERT_TRUE(r && r->has_error());
  EXPECT_EQ(r->error().code(), Error::BAD_REQUEST);
}

// §8.2 Only a COMPLETE capture whose files match its manifest is taken.
TEST_F(Upload, SubmitRefusesIncompleteOrInconsistentCaptures) {
  CoordinatorProcess coordinator(data(), {});
  Peer p(coordinator.endpoint());
  const std::string capture = MakeCapture(dir_.path(), "bag", 1, 1000, 3);
  CaptureManifest m;
  ReadMessage(capture + "/capture.txtpb", &m);
  m.set_state(CaptureManifest::IN_PROGRESS);
  WriteMessage(capture + "/capture.txtpb", m);
  Envelope r = SubmitDir(p, capture);
  ASSERT_TRUE(r.has_error());
  EXPECT_EQ(r.error().code(), Error::BAD_REQUEST);
  EXPECT_NE(r.error().message().find("COMPLETE"), std::string::npos) << r.error().message();

  m.set_state(CaptureManifest::COMPLETE);
  m.mutable_frames(0)->set_file("../escape.png");
  WriteMessage(capture + "/capture.txtpb", m);
  Envelope e;
  e.mutable_submit()->set_request_id(99);
  e.mutable_submit()->set_batch("b");
  e.mutable_submit()->set_manifest(ReadFileToString(capture + "/capture.txtpb"));
  CaptureFile* f = e.mutable_submit()->add_files();
  f->set_name("../escape.png");
  f->set_sha256(m.frames(0).sha256());
  std::optional<Envelope> reply = p.Request(e, 99);
  ASSERT_TRUE(reply && reply->has_error());
  EXPECT_EQ(reply->error().code(), Error::BAD_REQUEST);
  EXPECT_EQ(coordinator.Terminate(), 0);
}

// matscan submit: a batch of directories; the second run sends nothing.
TEST_F(Upload, MatscanSubmitUploadsOnceAndReportsDuplicates) {
  CoordinatorProcess coordinator(data(), {});
  const std::string a = MakeCapture(dir_.path(), "cup", 3, 20000, 4);
  const std::string b = MakeCapture(dir_.path(), "toy", 2, 30000, 5);
  const std::string log = dir_.path() + "/submit.log";
  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "submit", "--coordinator", coordinator.endpoint(),
                       "--batch", "evening", "--json", a, b},
                      log),
            0)
      << ReadFileToString(log);
  std::string out = ReadFileToString(log);
  EXPECT_NE(out.find("\"object\": \"cup\""), std::string::npos) << out;
  EXPECT_NE(out.find("\"object\": \"toy\""), std::string::npos) << out;
  EXPECT_NE(out.find("\"duplicate\": false"), std::string::npos) << out;
  std::filesystem::remove(log);
  ASSERT_EQ(
      RunToExit({MATSCAN_CLI_PATH, "submit", "--coordinator", coordinator.endpoint(), "--json", a},
                log),
      0);
  out = ReadFileToString(log);
  EXPECT_NE(out.find("\"duplicate\": true"), std::string::npos) << out;
  EXPECT_NE(out.find("\"bytes_sent\": 0,"), std::string::npos) << out;
  EXPECT_NE(out.find("\"files_already_stored\": 3,"), std::string::npos) << out;
  EXPECT_EQ(coordinator.Terminate(), 0);
  EXPECT_EQ(QueryInt(db(), "SELECT count(*) FROM captures"), 2);
  EXPECT_EQ(
      QueryInt(db(),
               "SELECT count(*) FROM objects o JOIN batches b ON b.id = o.batch_id WHERE b.name "
               "= 'evening'"),
      2);

  // A directory with a corrupt frame is refused with its name.
  std::ofstream(a + "/v00_light1.png", std::ios::app) << "x";
  std::filesystem::remove(log);
  CoordinatorProcess again(data(), {});
  EXPECT_EQ(RunToExit({MATSCAN_CLI_PATH, "submit", "--coordinator", again.endpoint(), a}, log), 1);
  EXPECT_NE(ReadFileToString(log).find("v00_light1.png"), std::string::npos)
      << ReadFileToString(log);
  EXPECT_EQ(RunToExit({MATSCAN_CLI_PATH, "submit", a}, log), 2) << "no --coordinator";
}

// matscan status, cancel and retry (§8.4, §8.5) on a submitted capture.
TEST_F(Upload, MatscanStatusCancelRetry) {
  CoordinatorProcess coordinator(data(), {});
  const std::string ep = coordinator.endpoint();
  const std::string capture = MakeCapture(dir_.path(), "lamp", 2, 5000, 8);
  const std::string log = dir_.path() + "/jobs.log";
  auto run = [&](std::vector<std::string> argv) {
    std::filesystem::remove(log);
    argv.insert(argv.begin(), MATSCAN_CLI_PATH);
    return RunToExit(argv, log);
  };
  ASSERT_EQ(run({"submit", "--coordinator", ep, capture}), 0) << ReadFileToString(log);
  ASSERT_EQ(run({"status", "--coordinator", ep, "--object", "1"}), 0) << ReadFileToString(log);
  EXPECT_NE(ReadFileToString(log).find("object 1: ACTIVE"), std::string::npos)
      << ReadFileToString(log);
  EXPECT_NE(ReadFileToString(log).find("geometry   PENDING"), std::string::npos)
      << ReadFileToString(log);
  ASSERT_EQ(run({"cancel", "--coordinator", ep, "--object", "1"}), 0) << ReadFileToString(log);
  EXPECT_NE(ReadFileToString(log).find("1 tasks cancelled"), std::string::npos)
      << ReadFileToString(log);
  ASSERT_EQ(run({"status", "--coordinator", ep, "--object", "1", "--json"}), 0);
  EXPECT_NE(ReadFileToString(log).find("\"object_state\":\"CANCELLED\""), std::string::npos)
      << ReadFileToString(log);
  ASSERT_EQ(run({"retry", "--coordinator", ep, "--object", "1"}), 0) << ReadFileToString(log);
  EXPECT_NE(ReadFileToString(log).find("1 tasks back to PENDING"), std::string::npos)
      << ReadFileToString(log);
  EXPECT_EQ(run({"cancel", "--coordinator", ep, "--object", "42"}), 1);
  EXPECT_NE(ReadFileToString(log).find("NOT_FOUND"), std::string::npos) << ReadFileToString(log);
  EXPECT_EQ(run({"cancel", "--coordinator", ep}), 2);
  EXPECT_EQ(coordinator.Terminate(), 0);
  EXPECT_EQ(
      QueryInt(
          db(),
          "SELECT count(*) FROM tasks WHERE state = 'PENDING' AND attempt = 0 AND retry_base = 0"),
      1);
}

// matscan submit survives a SIGKILL and restart of the coordinator in the
// middle of its upload: the capture is acknowledged exactly once, whole.
TEST_F(Upload, MatscanSubmitRidesOutACoordinatorRestart) {
  const std::string capture = MakeCapture(dir_.path(), "vase", 24, 1 << 20, 6);
  auto coordinator = std::make_unique<CoordinatorProcess>(data(), std::vector<std::string>{});
  const std::string endpoint = coordinator->endpoint();
  const std::string log = dir_.path() + "/submit.log";
  ChildIo io;
  io.stdout_path = io.stderr_path = log;
  Child submit({MATSCAN_CLI_PATH, "submit", "--coordinator", endpoint, "--json", capture}, io);
  // Kill the coordinator once the upload has begun (a blob or a .part exists).
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  auto begun = [&] {
    for (const char* sub : {"/incoming", "/blobs"}) {
      std::error_code ec;
      for (auto it = std::filesystem::recursive_directory_iterator(data() + sub, ec);
           !ec && it != std::filesystem::recursive_directory_iterator(); ++it) {
        if (it->is_regular_file()) return true;
      }
    }
    return false;
  };
  while (!begun() && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(milliseconds(2));
  ASSERT_TRUE(begun()) << "the upload never started";
  EXPECT_EQ(coordinator->Kill(), 128 + SIGKILL);
  coordinator = std::make_unique<CoordinatorProcess>(data(), std::vector<std::string>{}, endpoint);
  EXPECT_EQ(submit.Wait(), 0) << ReadFileToString(log);
  const std::string out = ReadFileToString(log);
  EXPECT_NE(out.find("\"object\": \"vase\""), std::string::npos) << out;
  // It was cut for real: the client had to reconnect to finish.
  ASSERT_NE(out.find("\"reconnects\": "), std::string::npos) << out;
  EXPECT_EQ(out.find("\"reconnects\": 0"), std::string::npos) << out;
  EXPECT_EQ(coordinator->Terminate(), 0);
  EXPECT_EQ(QueryText(db(), "PRAGMA integrity_check"), "ok");
  EXPECT_EQ(QueryInt(db(), "SELECT count(*) FROM captures"), 1);
  EXPECT_EQ(QueryInt(db(), "SELECT count(*) FROM capture_files"), 24);
  EXPECT_EQ(QueryInt(db(), "SELECT count(*) FROM blobs"), 25) << "24 frames and the manifest";
  CaptureManifest m;
  ReadMessage(capture + "/capture.txtpb", &m);
  for (const CapturedFrame& f : m.frames()) {
    EXPECT_EQ(Sha256Hex(ReadFileToString(data() + "/blobs/" + f.sha256().substr(0, 2) + "/" +
                                         f.sha256())),
              f.sha256());
  }
}

}  // namespace
}  // namespace matscan::testing
