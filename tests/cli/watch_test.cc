// matscan watch against a live batch: a real coordinator and worker on
// loopback, a batch of objects whose no-op tasks take a second each, and the
// command run in tmux (a terminal: redrawn in place) and into a file (not a
// terminal: lines). The bars move, it ends when the batch ends, Ctrl-C
// restores the cursor.

#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <regex>
#include <set>
#include <thread>

#include "tests/cli/run.h"
#include "tests/coordinator/coordinator_process.h"

namespace matscan::testing {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;

bool HaveTmux() { return std::system("command -v tmux >/dev/null 2>&1") == 0; }

// A tmux server of our own (its own socket), killed at the end.
class Tmux {
 public:
  explicit Tmux(const std::string& dir) : socket_(dir + "/tmux.sock") {}
  ~Tmux() { Run("kill-server", dir_null_); }

  // A detached 120x40 session running `command`, then printing its exit code.
  void Start(const std::string& command) {
    Run("new-session -d -x 120 -y 40 -s watch " + Quote(command + "; echo EXIT=$?; sleep 600"), dir_null_);
  }
  std::string Capture() { return Output("capture-pane -p -t watch"); }
  std::string CursorFlag() { return Output("display -p -t watch '#{cursor_flag}'"); }
  void Keys(const std::string& keys) { Run("send-keys -t watch " + keys, dir_null_); }

 private:
  static std::string Quote(const std::string& s) {
    std::string out = "'";
    for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
    return out + "'";
  }
  int Run(const std::string& args, const std::string& out) {
    return std::system(("tmux -S " + socket_ + " " + args + " >" + out + " 2>&1").c_str());
  }
  std::string Output(const std::string& args) {
    const std::string file = socket_ + ".out";
    Run(args, file);
    return Slurp(file);
  }
  std::string socket_;
  const std::string dir_null_ = "/dev/null";
};

class Watch : public ::testing::Test {
 protected:
  void SetUp() override {
    coordinator_ = std::make_unique<CoordinatorProcess>(data(), std::vector<std::string>{"--heartbeat-ms", "200"});
  }
  void TearDown() override {
    if (worker_) {
      EXPECT_EQ(worker_->Terminate(seconds(20)), 0);
    }
    EXPECT_EQ(coordinator_->Terminate(), 0);
  }
  std::string data() const { return dir_.path() + "/data"; }

  // `objects` objects of `tasks` no-op tasks of `sleep_ms` each, in `batch`.
  void SubmitBatch(const std::string& batch, int objects, int tasks, uint64_t sleep_ms) {
    Peer client(coordinator_->endpoint());
    for (int o = 0; o < objects; ++o) {
      Envelope e;
      SubmitTasks* s = e.mutable_submit_tasks();
      s->set_request_id(static_cast<uint64_t>(o + 1));
      s->set_kind("noop");
      s->set_batch(batch);
      s->set_object("object-" + std::to_string(o + 1));
      NoopInput input;
      input.set_sleep_ms(sleep_ms);
      for (int t = 0; t < tasks; ++t) s->add_inputs(input.SerializeAsString());
      const std::optional<Envelope> r = client.Request(e, static_cast<uint64_t>(o + 1));
      ASSERT_TRUE(r && r->has_done() && r->done().tasks_changed() == static_cast<uint32_t>(tasks));
    }
  }
  void StartWorker(int slots) {
    ChildIo io;
    io.stdout_path = io.stderr_path = dir_.path() + "/worker.log";
    worker_ = std::make_unique<Child>(
        std::vector<std::string>{MATSCAN_WORKER_PATH, "--coordinator", coordinator_->endpoint(), "--id", "w1",
                                 "--slots", std::to_string(slots), "--heartbeat-ms", "200", "--cache-dir",
                                 dir_.path() + "/cache"},
        io);
  }
  std::string WatchCommand(const std::string& flags) const {
    return std::string(MATSCAN_CLI) + " watch --coordinator " + coordinator_->endpoint() + " " + flags;
  }

  TempDir dir_;
  std::unique_ptr<CoordinatorProcess> coordinator_;
  std::unique_ptr<Child> worker_;
};

TEST_F(Watch, BarsMoveOnATerminalAndItEndsWithTheBatch) {
  if (!HaveTmux()) GTEST_SKIP() << "tmux is not installed (ops/setup installs it): matscan watch on a terminal is not tested";
  // 4 objects of 4 one-second tasks, one worker of 2 slots: about 8 s.
  SubmitBatch("evening", 4, 4, 1000);
  Tmux tmux(dir_.path());
  tmux.Start(WatchCommand("--batch evening --interval-ms 200"));
  // The same command off a terminal, beside it.
  ChildIo io;
  io.stdout_path = dir_.path() + "/watch.log";
  io.stderr_path = dir_.path() + "/watch.err";
  Child lines({MATSCAN_CLI, "watch", "--coordinator", coordinator_->endpoint(), "--batch", "evening",
               "--interval-ms", "200"},
              io);

  const std::regex batch_bar(R"(batch evening  \[([#.]{40})\] (\d)/4 objects ended)");
  const std::regex object_bar(R"(object-\d\s+evening\s+noop\s+\[([#.]{20})\] (\d)/4)");
  std::set<int> ended_seen;
  std::set<std::string> partial_object_bars;  // an object part done
  std::string screen;
  bool started = false;
  const auto deadline = std::chrono::steady_clock::now() + seconds(180);
  while (std::chrono::steady_clock::now() < deadline) {
    screen = tmux.Capture();
    std::smatch m;
    if (std::regex_search(screen, m, batch_bar)) {
      ended_seen.insert(std::stoi(m[2]));
      if (!started) {
        EXPECT_EQ(tmux.CursorFlag(), "0\n") << "the cursor is shown while redrawing";
        StartWorker(2);  // after the first frame: it shows the batch before anything ran
        started = true;
      }
    }
    for (auto it = std::sregex_iterator(screen.begin(), screen.end(), object_bar); it != std::sregex_iterator(); ++it) {
      const int done = std::stoi((*it)[2]);
      if (done > 0 && done < 4) partial_object_bars.insert((*it)[1]);
    }
    if (screen.find("EXIT=") != std::string::npos) break;
    std::this_thread::sleep_for(milliseconds(100));
  }
  ASSERT_NE(screen.find("EXIT=0"), std::string::npos) << "watch did not end with the batch:\n" << screen;
  EXPECT_NE(screen.find("the batch ended"), std::string::npos) << screen;
  EXPECT_EQ(tmux.CursorFlag(), "1\n") << "the cursor was not restored";
  // Redrawn in place: one frame on the screen, not one per refresh.
  size_t frames = 0;
  for (size_t at = 0; (at = screen.find("matscan watch  ", at)) != std::string::npos; ++at) ++frames;
  EXPECT_EQ(frames, 1u) << screen;
  EXPECT_TRUE(ended_seen.count(0)) << "never saw the batch before it ran";
  EXPECT_TRUE(ended_seen.count(4)) << screen;
  EXPECT_GE(ended_seen.size(), 3u) << "the batch's bar did not move through the batch";
  EXPECT_FALSE(partial_object_bars.empty()) << "never saw an object's bar part way";

  const auto line_deadline = std::chrono::steady_clock::now() + seconds(60);
  while (lines.Alive() && std::chrono::steady_clock::now() < line_deadline) std::this_thread::sleep_for(milliseconds(20));
  EXPECT_FALSE(lines.Alive()) << "watch off a terminal did not end with the batch";
  EXPECT_EQ(lines.Alive() ? lines.Kill() : lines.Wait(), 0) << Slurp(dir_.path() + "/watch.err");
  const std::string log = Slurp(dir_.path() + "/watch.log");
  EXPECT_EQ(log.find("\x1b"), std::string::npos) << "escapes off a terminal";
  EXPECT_GE(Lines(log), 3) << log;
  EXPECT_NE(log.find("evening: 0/4 done"), std::string::npos) << log;
  EXPECT_NE(log.find("evening: 4/4 done, 0 running, 0 uploaded"), std::string::npos) << log;
  EXPECT_NE(log.rfind("the batch ended\n"), std::string::npos) << log;
}

TEST_F(Watch, CtrlCRestoresTheCursor) {
  if (!HaveTmux()) GTEST_SKIP() << "tmux is not installed (ops/setup installs it): matscan watch on a terminal is not tested";
  SubmitBatch("night", 1, 1, 1000);  // never runs: no worker
  Tmux tmux(dir_.path());
  tmux.Start(WatchCommand("--forever --interval-ms 200"));
  std::string screen;
  const auto deadline = std::chrono::steady_clock::now() + seconds(60);
  while (screen.find("all batches") == std::string::npos && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(milliseconds(50));
    screen = tmux.Capture();
  }
  ASSERT_NE(screen.find("all batches  [....."), std::string::npos) << screen;
  EXPECT_EQ(tmux.CursorFlag(), "0\n");
  tmux.Keys("C-c");
  while (screen.find("EXIT=") == std::string::npos && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(milliseconds(50));
    screen = tmux.Capture();
  }
  EXPECT_NE(screen.find("EXIT=130"), std::string::npos) << screen;
  EXPECT_EQ(tmux.CursorFlag(), "1\n") << "the cursor was not restored";
}

}  // namespace
}  // namespace matscan::testing
