// CURVE and the ZAP allow-list (proto/PROTOCOL.md §11) against the real
// matscan-coordinator, matscan-worker and `matscan keys`, on ephemeral
// loopback ports. "Gets nothing" is observed over a bounded window after the
// coordinator has counted the refused handshake, never by a sleep.

#include "coordinator/curve.h"

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <fstream>
#include <sstream>

#include "storage/checksum.h"
#include "tests/child_process.h"
#include "tests/coordinator/coordinator_process.h"

namespace matscan::testing {
namespace {

using std::chrono::milliseconds;

const std::vector<std::string> kFast = {"--heartbeat-ms", "100", "--liveness", "10",
                                        "--backoff-ms",   "10"};

std::string ReadAll(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

uint64_t Value(const google::protobuf::RepeatedPtrField<Counter>& counters,
               const std::string& name) {
  for (const Counter& c : counters) {
    if (c.name() == name) return c.value();
  }
  return 0;
}

Envelope StatusRequestMessage(uint64_t id) {
  Envelope e;
  e.mutable_status()->set_request_id(id);
  return e;
}

class Curve : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_EQ(Cli({"keys", "generate", "--data", data()}), 0) << Log();
    server_public_ = jobs::ReadKeyFile(server_pub());
    client_ = MakeClient("client");
    ASSERT_EQ(Cli({"keys", "allow", "--data", data(), "--pub", dir_.path() + "/client.pub",
                   "--name", "client"}),
              0)
        << Log();
  }
  void TearDown() override {
    workers_.clear();
    if (coordinator_) {
      EXPECT_EQ(coordinator_->Terminate(), 0);
    }
  }
  void Start() { coordinator_ = std::make_unique<CoordinatorProcess>(data(), kFast); }

  std::string data() const { return dir_.path() + "/data"; }
  std::string server_pub() const { return data() + "/keys/coordinator.pub"; }
  std::string log() const { return dir_.path() + "/cli.log"; }
  std::string Log() const { return ReadAll(log()); }
  int Cli(std::vector<std::string> args) {
    args.insert(args.begin(), MATSCAN_CLI_PATH);
    return RunToExit(args, log());
  }
  // A new key pair NAME.key/.pub in the test directory (not allowed yet).
  jobs::CurveKeys MakeClient(const std::string& name) {
    const std::string base = dir_.path() + "/" + name;
    EXPECT_EQ(Cli({"keys", "generate", "--out", base}), 0) << Log();
    return jobs::LoadClientKeys(server_pub(), base + ".key");
  }

  // STATUS over an allowed connection.
  StatusReply Status() {
    Peer peer(coordinator_->endpoint(), client_);
    const uint64_t id = next_id_++;
    std::optional<Envelope> r = peer.Request(StatusRequestMessage(id), id);
    if (!r || !r->has_status_reply()) throw std::runtime_error("no STATUS reply");
    return r->status_reply();
  }
  uint64_t CounterOf(const std::string& name) { return Value(Status().counters(), name); }
  // Polls STATUS until the counter reaches `n` (a hang guard of 20 s).
  bool WaitForCounter(const std::string& name, uint64_t n) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (std::chrono::steady_clock::now() < deadline) {
      if (CounterOf(name) >= n) return true;
      std::this_thread::sleep_for(milliseconds(20));
    }
    return false;
  }
  // A peer with `keys` sends STATUS; once the coordinator has refused its
  // handshake (zap_refused grew), nothing arrives on it.
  void ExpectRefused(const jobs::CurveKeys& keys) {
    const uint64_t refused = CounterOf("zap_refused");
    Peer stranger(coordinator_->endpoint(), keys);
    stranger.Send(StatusRequestMessage(next_id_++));
    ASSERT_TRUE(WaitForCounter("zap_refused", refused + 1)) << "the handshake was not refused";
    EXPECT_FALSE(stranger.Receive(milliseconds(500)).has_value()) << "a refused key got an answer";
  }

  // The ClientError of a STATUS call with `keys` (the reply timeout is short,
  // the deadline a hang guard).
  std::string CallError(const jobs::CurveKeys& keys) {
    jobs::ClientConnection c(coordinator_->endpoint(), milliseconds(500), std::chrono::seconds(20),
                             keys);
    try {
      c.Call(StatusRequestMessage(0));
    } catch (const jobs::ClientError& e) {
      return e.what();
    }
    return "answered";
  }

  TempDir dir_;
  std::string server_public_;
  jobs::CurveKeys client_;
  std::unique_ptr<CoordinatorProcess> coordinator_;
  std::vector<std::unique_ptr<Child>> workers_;
  uint64_t next_id_ = 1;
};

// §11.1 An allowed client is answered; a worker with an allowed key runs tasks.
TEST_F(Curve, AllowedClientsAreAnsweredAndAWorkerRunsTasks) {
  const jobs::CurveKeys worker = MakeClient("worker");
  ASSERT_EQ(Cli({"keys", "allow", "--data", data(), "--key", worker.public_key, "--name", "w1"}), 0)
      << Log();
  Start();
  EXPECT_EQ(Status().workers(), 0u);
  EXPECT_GE(CounterOf("zap_accepted"), 1u);

  ChildIo io;
  io.stdout_path = io.stderr_path = dir_.path() + "/worker.log";
  workers_.push_back(std::make_unique<Child>(
      std::vector<std::string>{MATSCAN_WORKER_PATH, "--coordinator", coordinator_->endpoint(),
                               "--id", "w1", "--slots", "2", "--heartbeat-ms", "100", "--liveness",
                               "10", "--cache-dir", dir_.path() + "/cache", "--server-key",
                               server_pub(), "--key", dir_.path() + "/worker.key"},
      io));
  {
    Peer client(coordinator_->endpoint(), client_);
    Envelope e;
    SubmitTasks* s = e.mutable_submit_tasks();
    s->set_request_id(1);
    s->set_kind("noop");
    for (int i = 0; i < 20; ++i) s->add_inputs(NoopInput().SerializeAsString());
    std::optional<Envelope> r = client.Request(e, 1);
    ASSERT_TRUE(r && r->has_done()) << (r ? r->DebugString() : "no reply");
  }
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  uint64_t done = 0;
  while (std::chrono::steady_clock::now() < deadline &&
         (done = Value(Status().tasks_by_state(), "DONE")) < 20) {
    std::this_thread::sleep_for(milliseconds(20));
  }
  EXPECT_EQ(done, 20u) << ReadAll(dir_.path() + "/worker.log");
  EXPECT_EQ(CounterOf("zap_refused"), 0u);

  // The CLI with the flags, and with the environment's defaults.
  EXPECT_EQ(Cli({"status", "--coordinator", coordinator_->endpoint(), "--server-key", server_pub(),
                 "--key", dir_.path() + "/client.key"}),
            0)
      << Log();
  ::setenv("MATSCAN_SERVER_KEY", server_pub().c_str(), 1);
  ::setenv("MATSCAN_KEY", (dir_.path() + "/client.key").c_str(), 1);
  const int with_env = Cli({"status", "--coordinator", coordinator_->endpoint(), "--json"});
  ::unsetenv("MATSCAN_SERVER_KEY");
  ::unsetenv("MATSCAN_KEY");
  EXPECT_EQ(with_env, 0) << Log();
  EXPECT_NE(Log().find("zap_accepted"), std::string::npos) << Log();
}

// §11.1 Uploads and fetches (the rig agent's, a worker's blobs) over CURVE,
// chunks of the full 1 MiB included.
TEST_F(Curve, BlobsGoBothWaysEncrypted) {
  Start();
  std::string bytes(2 * jobs::kMaxChunkBytes + 12345, '\0');
  for (size_t i = 0; i < bytes.size(); ++i) bytes[i] = static_cast<char>((i * 7919) >> 3);
  const std::string sha = Sha256Hex(bytes);
  jobs::ClientConnection c(coordinator_->endpoint(), std::chrono::seconds(5),
                           std::chrono::seconds(30), client_);
  const jobs::ClientConnection::BlobUpload up = c.UploadBlob(
      sha, bytes.size(), [&](uint64_t o, uint64_t n) { return bytes.substr(o, n); },
      jobs::kMaxChunkBytes, "blob");
  EXPECT_EQ(up.sent, bytes.size());
  std::string back;
  uint64_t size = 0;
  while (back.size() < bytes.size()) back += c.Fetch(sha, back.size(), jobs::kMaxChunkBytes, &size);
  EXPECT_EQ(size, bytes.size());
  EXPECT_TRUE(back == bytes);
  EXPECT_EQ(c.reconnects(), 0);
  // Every client command takes the flags, both or neither.
  for (const char* command : {"submit", "status", "cancel", "retry"}) {
    EXPECT_EQ(Cli({command, "--coordinator", coordinator_->endpoint(), "--object", "1", "--key",
                   dir_.path() + "/client.key", "dir"}),
              2)
        << command;
  }
}

// §11.2 A key not on the list gets nothing, and is counted.
TEST_F(Curve, UnknownKeyGetsNothingAndIsCounted) {
  const jobs::CurveKeys stranger = MakeClient("stranger");
  Start();
  ExpectRefused(stranger);
  // A worker with it never becomes a worker, and its log says why.
  const std::string worker_log = dir_.path() + "/worker.log";
  ChildIo io;
  io.stdout_path = io.stderr_path = worker_log;
  workers_.push_back(std::make_unique<Child>(
      std::vector<std::string>{MATSCAN_WORKER_PATH, "--coordinator", coordinator_->endpoint(),
                               "--heartbeat-ms", "100", "--liveness", "3", "--cache-dir",
                               dir_.path() + "/cache", "--server-key", server_pub(), "--key",
                               dir_.path() + "/stranger.key"},
      io));
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (std::chrono::steady_clock::now() < deadline &&
         ReadAll(worker_log).find("refused this client's CURVE key") == std::string::npos) {
    std::this_thread::sleep_for(milliseconds(20));
  }
  EXPECT_NE(ReadAll(worker_log).find("refused this client's CURVE key " + stranger.public_key),
            std::string::npos)
      << ReadAll(worker_log);
  EXPECT_EQ(Status().workers(), 0u);
  EXPECT_EQ(CounterOf("workers_ready"), 0u);
  // The client library tells its user why instead of retrying until its deadline.
  const std::string why = CallError(stranger);
  EXPECT_NE(why.find("refused this client's CURVE key " + stranger.public_key), std::string::npos)
      << why;
}

// §11.2 A plaintext client of a CURVE coordinator gets nothing.
TEST_F(Curve, PlaintextClientGetsNothing) {
  Start();
  const uint64_t before = CounterOf("messages_received");
  Peer plain(coordinator_->endpoint());
  plain.Send(StatusRequestMessage(99));
  EXPECT_FALSE(plain.Receive(milliseconds(1000)).has_value());
  // Only our own STATUS requests reached the coordinator.
  EXPECT_EQ(CounterOf("messages_received"), before + 1);
  const std::string why = CallError({});
  EXPECT_NE(why.find("requires CURVE"), std::string::npos) << why;
}

// §11.3 Revoke and allow take effect without a restart, for new handshakes
// and for a connection that is already up.
TEST_F(Curve, RevokeAndAllowTakeEffectWithoutRestart) {
  const jobs::CurveKeys later = MakeClient("later");
  Start();
  ExpectRefused(later);
  ASSERT_EQ(Cli({"keys", "allow", "--data", data(), "--pub", dir_.path() + "/later.pub", "--name",
                 "later"}),
            0)
      << Log();
  Peer connected(coordinator_->endpoint(), later);
  ASSERT_TRUE(connected.Request(StatusRequestMessage(500), 500)) << "allowed key not answered";

  ASSERT_EQ(Cli({"keys", "revoke", "--data", data(), "later"}), 0) << Log();
  ExpectRefused(later);
  // The connection made before the revoke is ignored from now on.
  const uint64_t dropped = CounterOf("dropped_revoked");
  connected.Send(StatusRequestMessage(501));
  ASSERT_TRUE(WaitForCounter("dropped_revoked", dropped + 1));
  EXPECT_FALSE(connected.Receive(milliseconds(500)).has_value());
}

// §1.2 With keys the coordinator binds other addresses than loopback; --curve
// without a key, and a non-loopback bind without keys, are refused.
TEST_F(Curve, KeysAllowANonLoopbackBind) {
  coordinator_ = std::make_unique<CoordinatorProcess>(data(), kFast, "tcp://0.0.0.0:0");
  EXPECT_EQ(coordinator_->endpoint().rfind("tcp://0.0.0.0:", 0), 0u) << coordinator_->endpoint();
  const std::string bare = dir_.path() + "/bare";
  const std::string log2 = dir_.path() + "/refused.log";
  EXPECT_EQ(RunToExit({MATSCAN_COORDINATOR_PATH, "--data", bare, "--curve"}, log2), 1);
  EXPECT_EQ(
      RunToExit({MATSCAN_COORDINATOR_PATH, "--data", bare, "--bind", "tcp://0.0.0.0:0"}, log2), 1);
  EXPECT_NE(ReadAll(log2).find("matscan keys generate --data"), std::string::npos) << ReadAll(log2);
}

// matscan keys: generate never overwrites and keeps the secret 0600.
TEST_F(Curve, KeysGenerateNeverOverwrites) {
  const std::string base = dir_.path() + "/op";
  const std::string out = dir_.path() + "/gen.out";
  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "keys", "generate", "--out", base}, out), 0);
  struct stat st;
  ASSERT_EQ(::stat((base + ".key").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  const std::string secret = ReadAll(base + ".key"), pub = ReadAll(base + ".pub");
  EXPECT_EQ(pub.size(), 41u);
  EXPECT_NE(ReadAll(out).find(pub), std::string::npos) << "prints the public key";
  EXPECT_EQ(jobs::PublicKeyOf(jobs::ReadKeyFile(base + ".key")), jobs::ReadKeyFile(base + ".pub"));
  EXPECT_EQ(Cli({"keys", "generate", "--out", base}), 1);
  EXPECT_EQ(ReadAll(base + ".key"), secret);
  EXPECT_EQ(ReadAll(base + ".pub"), pub);
  // The coordinator's pair is kept as well: the same public key again.
  const std::string again = dir_.path() + "/again.out";
  EXPECT_EQ(RunToExit({MATSCAN_CLI_PATH, "keys", "generate", "--data", data()}, again), 0);
  EXPECT_NE(ReadAll(again).find(server_public_), std::string::npos);
  EXPECT_EQ(jobs::ReadKeyFile(server_pub()), server_public_);
  EXPECT_EQ(Cli({"keys", "generate"}), 2);
}

// matscan keys allow | list | revoke, and their refusals.
TEST_F(Curve, KeysAllowListRevoke) {
  const std::string pub = jobs::GenerateKeyPair().public_key;
  const std::string out = dir_.path() + "/list.out";
  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "keys", "allow", "--data", data(), "--key", pub, "--name",
                       "agent-1"},
                      out),
            0);
  EXPECT_NE(ReadAll(out).find("allowed agent-1 " + pub), std::string::npos) << ReadAll(out);
  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "keys", "list", "--data", data(), "--json"}, out), 0);
  EXPECT_NE(ReadAll(out).find("{\"coordinator_public_key\": \"" + server_public_ +
                              "\", \"allowed\": [{\"name\": \"client\", \"key\": \"" +
                              client_.public_key + "\"}, {\"name\": \"agent-1\", \"key\": \"" +
                              pub + "\"}]}"),
            std::string::npos)
      << ReadAll(out);

  // Refusals: one line naming the field or the file, exit 1.
  const auto refused = [&](std::vector<std::string> args, const std::string& names) {
    const std::string err = dir_.path() + "/err.out";
    std::remove(err.c_str());
    args.insert(args.begin(), MATSCAN_CLI_PATH);
    EXPECT_EQ(RunToExit(args, err), 1) << ReadAll(err);
    const std::string text = ReadAll(err);
    EXPECT_NE(text.find(names), std::string::npos) << text;
    EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 1) << text;
  };
  refused({"keys", "allow", "--data", data(), "--key", "short", "--name", "x"}, "--key");
  refused({"keys", "allow", "--data", data(), "--key", pub, "--name", "again"}, "/keys/allowed");
  refused({"keys", "allow", "--data", data(), "--key", jobs::GenerateKeyPair().public_key, "--name",
           "agent-1"},
          "/keys/allowed");
  refused({"keys", "allow", "--data", data(), "--key", jobs::GenerateKeyPair().public_key, "--name",
           "bad name"},
          "--name");
  refused({"keys", "revoke", "--data", data(), "nobody"}, "/keys/allowed");
  EXPECT_EQ(Cli({"keys", "allow", "--data", data(), "--name", "y"}), 2) << "no key";
  EXPECT_EQ(Cli({"keys", "frobnicate"}), 2);

  ASSERT_EQ(Cli({"keys", "revoke", "--data", data(), pub}), 0) << Log();
  const std::string after = dir_.path() + "/after.out";
  ASSERT_EQ(RunToExit({MATSCAN_CLI_PATH, "keys", "list", "--data", data()}, after), 0);
  EXPECT_EQ(ReadAll(after).find(pub), std::string::npos) << ReadAll(after);
  EXPECT_NE(ReadAll(after).find("allowed clients: 1\n  client "), std::string::npos)
      << ReadAll(after);
}

// The allow-list's format: comments, blank lines, spaces; a bad line names
// the file and the line.
TEST(AllowList, CommentsKeysAndErrors) {
  const std::string a = jobs::GenerateKeyPair().public_key, b = jobs::GenerateKeyPair().public_key;
  const std::vector<jobs::AllowedKey> list = jobs::ParseAllowList(
      "# a comment\n#" + b + " commented-out\n\n" + a + " a\n  " + b + " b  \n", "F");
  ASSERT_EQ(list.size(), 2u);
  EXPECT_EQ(list[0].key, a);
  EXPECT_EQ(list[0].line, 4);
  EXPECT_EQ(list[1].name, "b");
  EXPECT_THROW(jobs::ParseAllowList("short a\n", "F"), jobs::KeyError);
  EXPECT_THROW(jobs::ParseAllowList(a + "\n", "F"), jobs::KeyError);
  EXPECT_THROW(jobs::ParseAllowList(a + " a\n" + a + " b\n", "F"), jobs::KeyError);
  EXPECT_THROW(jobs::ParseAllowList(a + " a\n" + b + " a\n", "F"), jobs::KeyError);
  try {
    jobs::ParseAllowList("\n" + a + " a b\n", "F");
    FAIL();
  } catch (const jobs::KeyError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("F:2: ", 0), 0u) << e.what();
  }
}

}  // namespace
}  // namespace matscan::testing
