// The fault suite (issue 13): bounded rounds of random faults against the
// real programs on loopback - workers SIGKILLed, SIGTERMed and SIGSTOPped past
// their liveness, short-lived workers SIGKILLed 20..300 ms after their READY
// (mostly mid-task), the coordinator SIGKILLed and restarted in the middle of
// its commits and of uploads - while a batch of tasks runs and captures are
// uploaded. Nothing acknowledged may be lost and nothing may be stored twice.
// Ends with one line: rounds, faults, captures and results lost, duplicates.
//
// A second test runs workers and uploads through a TCP proxy that pauses,
// drops and truncates (tests/coordinator/fault_proxy.h).
//
// MATSCAN_FAULT_ROUNDS (8), MATSCAN_FAULT_FLASH_KILLS (26 a round),
// MATSCAN_FAULT_PROXY_ROUNDS (3) and MATSCAN_FAULT_SEED (1) bound and
// reproduce it.

#include <gtest/gtest.h>
#include <signal.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <set>
#include <sstream>
#include <thread>

#include "jobs.pb.h"
#include "storage/blob_store.h"
#include "tests/child_process.h"
#include "tests/coordinator/coordinator_process.h"
#include "tests/coordinator/database_query.h"
#include "tests/coordinator/fault_checks.h"
#include "tests/coordinator/fake_capture.h"
#include "tests/coordinator/fault_proxy.h"

namespace matscan::testing {
namespace {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;


struct Tally {
  int rounds = 0, faults = 0, worker_kills = 0, worker_stops = 0, worker_terms = 0,
      coordinator_kills = 0;
  int flash_kills = 0,
      flash_kills_leased = 0;  // the fast phase's SIGKILLs, and those of a worker holding a lease
  int short_pauses = 0, long_pauses = 0, drops = 0, truncations = 0;  // the proxy's
  int db_full = 0, blob_full = 0;
  int64_t results_lost = 0, captures_lost = 0, duplicates = 0, tasks = 0, captures = 0;
};

class Round {
 public:
  // With `proxied`, workers and uploads reach the coordinator through a
  // FaultProxy (ProxyFault); the test's own requests go to it directly.
  Round(const std::string& dir, uint32_t seed, bool proxied = false) : dir_(dir), rng_(seed) {
    std::filesystem::create_directories(dir_);
    coordinator_ = std::make_unique<CoordinatorProcess>(data(), kCoordinatorFlags);
    endpoint_ = peer_endpoint_ = coordinator_->endpoint();
    if (proxied) {
      proxy_ = std::make_unique<FaultProxy>(std::stoi(endpoint_.substr(endpoint_.rfind(':') + 1)));
      peer_endpoint_ = proxy_->endpoint();
    }
    for (int w = 0; w < 3; ++w) workers_.push_back(StartWorker());
  }
  ~Round() {
    for (auto& w : workers_) w->Signal(SIGCONT);
  }

  std::string data() const { return dir_ + "/data"; }
  std::string db() const { return data() + "/matscan.db"; }

  // `n` noop tasks of min_ms..max_ms, acknowledged (committed) before it returns.
  int64_t SubmitNoops(int n, int min_ms = 0, int max_ms = 40) {
    Peer client(endpoint_);
    Envelope e;
    SubmitTasks* s = e.mutable_submit_tasks();
    s->set_request_id(1);
    s->set_kind("noop");
    for (int i = 0; i < n; ++i) {
      NoopInput input;
      input.set_sleep_ms(min_ms + rng_() % (max_ms - min_ms + 1));
      s->add_inputs(input.SerializeAsString());
    }
    std::optional<Envelope> r = client.Request(e, 1);
    if (!r || !r->has_done()) throw std::runtime_error("SUBMIT_TASKS not acknowledged");
    return r->done().tasks_changed();
  }

  // `matscan submit` of one capture, running while the faults go on.
  void StartUpload(const std::string& name) {
    const std::string capture = MakeCapture(dir_ + "/captures", name, 6, 200000, rng_());
    ChildIo io;
    io.stdout_path = io.stderr_path = dir_ + "/submit-" + name + ".log";
    uploads_.push_back(std::make_unique<Child>(
        std::vector<std::string>{MATSCAN_CLI_PATH, "submit", "--coordinator", peer_endpoint_,
                                 "--batch", "faults", "--timeout-ms", "60000", capture},
        io));
    upload_names_.push_back(name);
  }

  // One random fault.
  void Fault(Tally* t) {
    ResumeStopped();
    int pick = static_cast<int>(rng_() % 100);
    const size_t w = rng_() % workers_.size();
    if (pick >= 55 && pick < 75 && stopped_ >= 0) pick = 0;  // one stopped worker at a time
    if (static_cast<int>(w) == stopped_) {  // about to be killed or ended: let it go on first
      workers_[w]->Signal(SIGCONT);
      stopped_ = -1;
    }
    if (pick < 40) {
      workers_[w]->Kill();
      workers_[w] = StartWorker();
      ++t->worker_kills;
    } else if (pick < 55) {
      workers_[w]->Terminate(std::chrono::seconds(10));
      workers_[w] = StartWorker();
      ++t->worker_terms;
    } else if (pick < 75) {
      // Stopped past its liveness (3 x 200 ms): its tasks go elsewhere; when
      // it goes on, its late results must be ignored.
      workers_[w]->Signal(SIGSTOP);
      stopped_ = static_cast<int>(w);
      resume_at_ = Clock::now() + milliseconds(900 + rng_() % 600);
      ++t->worker_stops;
    } else {
      // What the coordinator has made DONE must stay DONE, at the same
      // attempt, through its death: a lost commit would run a task again.
      done_before_kills_.push_back(QueryText(db(), kDoneSql));
      coordinator_->Kill();
      coordinator_ = std::make_unique<CoordinatorProcess>(data(), kCoordinatorFlags, endpoint_);
      ++t->coordinator_kills;
    }
    ++t->faults;
  }

  // The fast phase, beside the other faults: three short-lived workers at a
  // time, each SIGKILLed a random 20..300 ms after it is READY (the
  // coordinator has recorded it; a worker takes longer than that to load its
  // libraries), `kills` times in all, while tasks of 100..300 ms flow (more
  // are submitted whenever fewer than 8 wait). Before each kill the database
  // says whether the worker held a lease (committed before its ASSIGN is
  // sent): killed mid-task. Call often (every 15 ms or so).
  void FlashTick(int kills, Tally* t) {
    const auto now = Clock::now();
    if (flash_killed_ < kills && now >= next_refill_) {
      next_refill_ = now + milliseconds(200);
      if (QueryInt(db(), "SELECT count(*) FROM tasks WHERE kind = 'noop' AND state = 'PENDING'") <
          8) {
        submitted_ += SubmitNoops(12, 100, 300);
      }
    }
    for (Flash& f : flashes_) {
      if (!f.child) {
        if (flash_started_ >= kills) continue;
        f.id = "f" + std::to_string(++flash_started_);
        f.child = StartWorker(f.id);
        f.die_at = {};
        f.ready_by = now + std::chrono::seconds(30);  // a hang guard
        continue;
      }
      if (f.die_at == Clock::time_point{}) {
        if (QueryInt(db(), "SELECT count(*) FROM workers WHERE worker_id = '" + f.id +
                               "' AND state = 'CONNECTED'") > 0) {
          f.die_at = now + milliseconds(20 + rng_() % 281);
        } else if (now < f.ready_by) {
          continue;
        } else {
          f.die_at = now;
        }
      }
      if (now < f.die_at) continue;
      const int64_t leased = QueryInt(
          db(), "SELECT count(*) FROM tasks WHERE state = 'LEASED' AND lease_owner LIKE '" + f.id +
                    "/%'");
      f.child->Kill();
      f.child.reset();
      ++flash_killed_;
      ++t->flash_kills;
      ++t->faults;
      if (leased > 0) ++t->flash_kills_leased;
    }
  }
  int flash_killed() const { return flash_killed_; }
  // Sleeps `d` while the fast phase goes on.
  void Idle(milliseconds d, int kills, Tally* t) {
    const auto until = Clock::now() + d;
    while (Clock::now() < until) {
      FlashTick(kills, t);
      std::this_thread::sleep_for(milliseconds(15));
    }
  }
  // Every noop task acknowledged so far.
  int64_t submitted() const { return submitted_; }
  void AddSubmitted(int64_t n) { submitted_ += n; }

  // One fault of the link between the workers (and uploads) and the
  // coordinator: a pause shorter than the liveness (3 x 200 ms), a few
  // longer ones (at most 2 a round, to keep the time bounded), a drop of
  // every connection, or a truncation mid-frame. Waits for a pause to end
  // first, so that each fault is one of its own.
  void ProxyFault(Tally* t) {
    while (proxy_->Paused()) std::this_thread::sleep_for(milliseconds(5));
    const int pick = static_cast<int>(rng_() % 100);
    if (pick < 40 || (pick < 50 && long_pauses_ >= 2)) {
      proxy_->Pause(milliseconds(100 + rng_() % 301));
      ++t->short_pauses;
    } else if (pick < 50) {
      proxy_->Pause(milliseconds(900 + rng_() % 601));
      ++long_pauses_;
      ++t->long_pauses;
    } else if (pick < 75) {
      proxy_->DropAll();
      ++t->drops;
    } else {
      proxy_->TruncateNext();
      ++t->truncations;
    }
    ++t->faults;
  }
  FaultProxy::Stats proxy_stats() { return proxy_->stats(); }

  void ResumeStopped() {
    if (stopped_ >= 0 && Clock::now() >= resume_at_) {
      workers_[stopped_]->Signal(SIGCONT);
      stopped_ = -1;
    }
  }

  // Tasks DONE before a coordinator kill that are not DONE now at the same
  // attempt: results lost (run again).
  int64_t RerunAfterKills() {
    std::set<std::string> now;
    std::stringstream in(QueryText(db(), kDoneSql));
    for (std::string t; std::getline(in, t, ',');) now.insert(t);
    std::set<std::string> lost;
    for (const std::string& before : done_before_kills_) {
      std::stringstream was(before);
      for (std::string t; std::getline(was, t, ',');) {
        if (!now.count(t)) lost.insert(t);
      }
    }
    return static_cast<int64_t>(lost.size());
  }

  bool UploadsDone() {
    for (auto& u : uploads_) {
      if (u->Alive()) return false;
    }
    return true;
  }

  // Names of the captures `matscan submit` reported acknowledged (exit 0).
  std::vector<std::string> Acknowledged() {
    std::vector<std::string> names;
    for (size_t i = 0; i < uploads_.size(); ++i) {
      if (uploads_[i]->Wait() == 0) names.push_back(upload_names_[i]);
    }
    return names;
  }

  void Stop() {
    if (stopped_ >= 0) workers_[stopped_]->Signal(SIGCONT);
    stopped_ = -1;
    for (auto& w : workers_) w->Terminate(std::chrono::seconds(10));
    coordinator_->Terminate();
    proxy_.reset();
  }

 private:
  // The DONE no-op tasks as id:attempt, by id.
  static constexpr const char* kDoneSql =
      "SELECT group_concat(id || ':' || attempt) FROM (SELECT id, attempt FROM tasks WHERE kind = "
      "'noop' AND "
      "state = 'DONE' ORDER BY id)";
  const std::vector<std::string> kCoordinatorFlags = {
      "--heartbeat-ms", "200", "--lease-ms",     "3000",
      "--backoff-ms",   "20",  "--max-attempts", "1000"};

  std::unique_ptr<Child> StartWorker(std::string id = "") {
    if (id.empty()) id = "w" + std::to_string(next_worker_++);
    ChildIo io;
    io.stdout_path = io.stderr_path = dir_ + "/" + id + ".log";
    return std::make_unique<Child>(
        std::vector<std::string>{MATSCAN_WORKER_PATH, "--coordinator", peer_endpoint_, "--id", id,
                                 "--slots", "2", "--heartbeat-ms", "200", "--cache-dir",
                                 dir_ + "/cache-" + id, "--cache-mb", "64"},
        io);
  }

  std::string dir_;
  std::mt19937 rng_;
  std::unique_ptr<CoordinatorProcess> coordinator_;
  std::string endpoint_, peer_endpoint_;
  std::unique_ptr<FaultProxy> proxy_;
  int long_pauses_ = 0;
  std::vector<std::unique_ptr<Child>> workers_;
  std::vector<std::unique_ptr<Child>> uploads_;
  std::vector<std::string> upload_names_;
  int stopped_ = -1;  // the worker SIGSTOPped, by index
  Clock::time_point resume_at_;
  std::vector<std::string> done_before_kills_;
  int next_worker_ = 1;
  struct Flash {
    std::unique_ptr<Child> child;
    std::string id;
    Clock::time_point ready_by, die_at;
  };
  std::vector<Flash> flashes_ = std::vector<Flash>(3);
  int flash_started_ = 0, flash_killed_ = 0;
  Clock::time_point next_refill_;
  int64_t submitted_ = 0;
};

// After a round has stopped: every noop task DONE exactly once with one
// stored result (a task DONE before a coordinator kill still DONE at that
// attempt), every acknowledged capture stored once and whole.
void CheckStored(const std::string& data, int64_t tasks, const std::vector<std::string>& captures,
                 Tally* t);

void CheckRound(Round& round, const std::vector<std::string>& acknowledged, size_t uploads,
                int64_t submitted, Tally* tally) {
  tally->results_lost += round.RerunAfterKills();
  CheckStored(round.data(), submitted, acknowledged, tally);
  EXPECT_EQ(acknowledged.size(), uploads) << "an upload gave up";
}

// Rounds [first, last) of MATSCAN_FAULT_ROUNDS (8), split over two tests so
// that ctest -j2 runs them side by side; `part` names the summary line.
void WorkerAndCoordinatorRounds(int part) {
  const int rounds = EnvInt("MATSCAN_FAULT_ROUNDS", 8);
  const int first = part == 0 ? 0 : rounds / 2, last = part == 0 ? rounds / 2 : rounds;
  const uint32_t seed = static_cast<uint32_t>(EnvInt("MATSCAN_FAULT_SEED", 1));
  // SIGKILLs of short-lived workers per round (MATSCAN_FAULT_FLASH_KILLS): 8 x 26 = 208 in CI.
  const int flash_kills = EnvInt("MATSCAN_FAULT_FLASH_KILLS", 26);
  const std::string root =
      (std::filesystem::temp_directory_path() /
       ("matscan_faults_" + std::to_string(part) + "_" + std::to_string(::getpid())))
          .string();
  Tally t;
  for (int r = first; r < last; ++r) {
    SCOPED_TRACE("round " + std::to_string(r) + " (MATSCAN_FAULT_SEED=" + std::to_string(seed) +
                 ")");
    Round round(root + "/round" + std::to_string(r), seed * 1000 + r);
    ASSERT_EQ(round.SubmitNoops(400), 400);
    round.AddSubmitted(400);
    for (int u = 0; u < 3; ++u)
      round.StartUpload("object-" + std::to_string(r) + "-" + std::to_string(u));
    std::mt19937 timing(seed * 7 + r);
    const auto deadline = Clock::now() + std::chrono::seconds(240);
    int faults_this_round = 0;
    while (Clock::now() < deadline) {
      const bool tasks_done =
          QueryInt(round.db(),
                   "SELECT count(*) FROM tasks WHERE kind = 'noop' AND state = 'DONE'") ==
          round.submitted();
      if (tasks_done && round.UploadsDone() && faults_this_round >= 8 &&
          round.flash_killed() >= flash_kills)
        break;
      round.Idle(milliseconds(150 + timing() % 450), flash_kills, &t);
      // At most 30 faults a round, then it drains: a loaded machine must not
      // be kept from finishing by faults drawn for as long as it is unfinished.
      if ((!tasks_done || faults_this_round < 8 || !round.UploadsDone()) &&
          faults_this_round < 30) {
        round.Fault(&t);
        ++faults_this_round;
      } else {
        round.ResumeStopped();
      }
    }
    ASSERT_LT(Clock::now(), deadline) << "the round did not finish (hang guard)";
    const std::vector<std::string> acknowledged = round.Acknowledged();
    const int64_t submitted = round.submitted();
    round.Stop();
    CheckRound(round, acknowledged, 3, submitted, &t);
    ++t.rounds;
  }
  std::printf(
      "faults (workers, coordinator, part %d of 2): %d rounds, %d faults injected (%d short-lived "
      "worker "
      "SIGKILLs, %d of them holding a "
      "lease; "
      "%d worker SIGKILLs, %d SIGTERMs, %d SIGSTOPs past liveness, %d coordinator SIGKILLs); %lld "
      "tasks and %lld captures acknowledged; captures lost %lld, results lost "
      "%lld, duplicates %lld\n",
      part + 1, t.rounds, t.faults, t.flash_kills, t.flash_kills_leased, t.worker_kills,
      t.worker_terms, t.worker_stops, t.coordinator_kills, static_cast<long long>(t.tasks),
      static_cast<long long>(t.captures), static_cast<long long>(t.captures_lost),
      static_cast<long long>(t.results_lost), static_cast<long long>(t.duplicates));
  EXPECT_EQ(t.captures_lost, 0);
  EXPECT_EQ(t.results_lost, 0);
  EXPECT_EQ(t.duplicates, 0);
  EXPECT_GE(t.flash_kills, (last - first) * flash_kills);
  EXPECT_GT(t.flash_kills_leased, 0) << "no short-lived worker was killed holding a lease: the "
                                        "fast phase killed idle workers only";
  EXPECT_GE(t.coordinator_kills, 1)
      << "no coordinator fault was drawn: the suite proved less than it says";
  std::filesystem::remove_all(root);
}

TEST(Faults, NothingAcknowledgedIsLostNorStoredTwiceThroughRandomFaults) {
  WorkerAndCoordinatorRounds(0);
}
TEST(Faults, NothingAcknowledgedIsLostNorStoredTwiceThroughRandomFaultsPart2) {
  WorkerAndCoordinatorRounds(1);
}

// Workers and uploads through a TCP proxy that pauses (shorter and, a few
// times, longer than the liveness), drops every connection and cuts frames
// in the middle; the coordinator serves on, workers reconnect and uploads
// resume, and nothing is lost or stored twice.
TEST(Faults, AProxyThatPausesDropsAndTruncatesLosesNothing) {
  const int rounds = EnvInt("MATSCAN_FAULT_PROXY_ROUNDS", 3);
  const uint32_t seed = static_cast<uint32_t>(EnvInt("MATSCAN_FAULT_SEED", 1));
  const std::string root = (std::filesystem::temp_directory_path() /
                            ("matscan_faults_proxy_" + std::to_string(::getpid())))
                               .string();
  Tally t;
  FaultProxy::Stats seen;
  for (int r = 0; r < rounds; ++r) {
    SCOPED_TRACE("proxy round " + std::to_string(r) +
                 " (MATSCAN_FAULT_SEED=" + std::to_string(seed) + ")");
    Round round(root + "/round" + std::to_string(r), seed * 1000 + 500 + r, /*proxied=*/true);
    ASSERT_EQ(round.SubmitNoops(300, 0, 60), 300);
    round.AddSubmitted(300);
    for (int u = 0; u < 2; ++u)
      round.StartUpload("proxied-" + std::to_string(r) + "-" + std::to_string(u));
    std::mt19937 timing(seed * 11 + r);
    const auto deadline = Clock::now() + std::chrono::seconds(240);
    int faults_this_round = 0;
    while (Clock::now() < deadline) {
      const bool tasks_done =
          QueryInt(round.db(),
                   "SELECT count(*) FROM tasks WHERE kind = 'noop' AND state = 'DONE'") ==
          round.submitted();
      if (tasks_done && round.UploadsDone() && faults_this_round >= 10) break;
      std::this_thread::sleep_for(milliseconds(100 + timing() % 300));
      // At most 40 faults a round, then it drains (a hang guard for a loaded machine).
      if (faults_this_round < 40) {
        round.ProxyFault(&t);
        ++faults_this_round;
      }
    }
    ASSERT_LT(Clock::now(), deadline) << "the round did not finish (hang guard)";
    const std::vector<std::string> acknowledged = round.Acknowledged();
    const int64_t submitted = round.submitted();
    const FaultProxy::Stats s = round.proxy_stats();
    seen.connections += s.connections;
    seen.truncations += s.truncations;
    seen.drops += s.drops;
    round.Stop();
    CheckRound(round, acknowledged, 2, submitted, &t);
    ++t.rounds;
  }
  std::printf(
      "faults (proxy): %d rounds, %d faults injected (%d pauses shorter than the liveness, %d "
      "longer, %d drops "
      "of every connection (%llu connections closed), %d truncations (%llu frames cut)); %llu "
      "connections; %lld "
      "tasks and %lld captures acknowledged; captures lost %lld, results lost %lld, duplicates "
      "%lld\n",
      t.rounds, t.faults, t.short_pauses, t.long_pauses, t.drops,
      static_cast<unsigned long long>(seen.drops), t.truncations,
      static_cast<unsigned long long>(seen.truncations),
      static_cast<unsigned long long>(seen.connections), static_cast<long long>(t.tasks),
      static_cast<long long>(t.captures), static_cast<long long>(t.captures_lost),
      static_cast<long long>(t.results_lost), static_cast<long long>(t.duplicates));
  EXPECT_EQ(t.captures_lost, 0);
  EXPECT_EQ(t.results_lost, 0);
  EXPECT_EQ(t.duplicates, 0);
  EXPECT_GT(seen.truncations, 0u) << "no frame was cut: the suite proved less than it says";
  EXPECT_GT(t.long_pauses, 0) << "no pause past the liveness was drawn";
  std::filesystem::remove_all(root);
}

// A coordinator counter from STATUS (0 when absent, -1 when no reply).
int64_t Counter(const std::string& endpoint, const std::string& name) {
  Peer client(endpoint);
  Envelope e;
  e.mutable_status()->set_request_id(7);
  std::optional<Envelope> r = client.Request(e, 7);
  if (!r || !r->has_status_reply()) return -1;
  for (const auto& c : r->status_reply().counters()) {
    if (c.name() == name) return static_cast<int64_t>(c.value());
  }
  return 0;
}

// A noop input of about `pad` bytes: NoopInput and an unknown bytes field
// (15) that the worker's parser keeps and ignores.
std::string PaddedNoop(size_t pad) {
  NoopInput input;
  std::string s = input.SerializeAsString();
  s += static_cast<char>((15 << 3) | 2);
  for (size_t n = pad;; n >>= 7) {
    if (n < 0x80) {
      s += static_cast<char>(n);
      break;
    }
    s += static_cast<char>((n & 0x7f) | 0x80);
  }
  return s + std::string(pad, 'x');
}

bool WaitUntil(const std::function<bool()>& done, std::chrono::seconds guard) {
  const auto deadline = Clock::now() + guard;
  while (Clock::now() < deadline) {
    if (done()) return true;
    std::this_thread::sleep_for(milliseconds(20));
  }
  return done();
}

// A tmpfs mounted for the test, unmounted on every exit path.
class TmpfsMount {
 public:
  TmpfsMount(const std::string& dir, const std::string& size, const std::string& log) : dir_(dir) {
    std::filesystem::create_directories(dir);
    mounted_ =
        ::geteuid() == 0 &&
        RunToExit({"/bin/mount", "-t", "tmpfs", "-o", "size=" + size, "tmpfs", dir}, log) == 0;
  }
  ~TmpfsMount() {
    if (mounted_) RunToExit({"/bin/umount", "-l", dir_}, "/dev/null");
  }
  bool mounted() const { return mounted_; }

 private:
  std::string dir_;
  bool mounted_ = false;
};

// Checks what a round left: every noop task DONE once, every capture
// once and whole, every recorded blob's bytes hashing to its name.
void CheckStored(const std::string& data, int64_t tasks, const std::vector<std::string>& captures,
                 Tally* t) {
  const std::string db = data + "/matscan.db";
  EXPECT_EQ(QueryText(db, "PRAGMA integrity_check"), "ok");
  const int64_t rows = QueryInt(db, "SELECT count(*) FROM tasks WHERE kind = 'noop'");
  const int64_t done =
      QueryInt(db, "SELECT count(*) FROM tasks WHERE kind = 'noop' AND state = 'DONE'");
  const int64_t results =
      QueryInt(db, "SELECT count(*) FROM tasks WHERE kind = 'noop' AND output IS NOT NULL");
  t->results_lost += tasks - done;
  t->duplicates += (rows - tasks) + (results - done);
  t->tasks += tasks;
  for (const std::string& name : captures) {
    const CaptureCheck c = CheckCaptureStoredOnce(db, data, name, 6);
    t->captures_lost += c.lost;
    t->duplicates += c.duplicates;
    ++t->captures;
  }
  for (const auto& row : QueryRows(db, "SELECT sha256 FROM blobs")) {
    const std::string path = storage::BlobStore::PathIn(data, row[0]);
    if (!std::filesystem::exists(path) || Sha256Hex(ReadFileToString(path)) != row[0])
      ++t->captures_lost;
  }
}

// The disk full, twice: (a) the database at its size limit (--max-db-mb,
// PRAGMA max_page_count), (b) a real full filesystem under the blob store (a
// tmpfs, as root). Each is refused with ERROR STORAGE_FULL naming what is
// full, the coordinator serves on, nothing stored is lost; when there is room
// again (a restart with a larger limit, the filler removed) the peers send
// the refused work again and it completes, once.
TEST(Faults, AFullDatabaseAndAFullBlobStoreRefuseAndResume) {
  const std::string root = (std::filesystem::temp_directory_path() /
                            ("matscan_faults_full_" + std::to_string(::getpid())))
                               .string();
  std::filesystem::create_directories(root);
  Tally t;
  int refusals = 0;
  const std::vector<std::string> flags = {"--heartbeat-ms", "200", "--lease-ms",     "3000",
                                          "--backoff-ms",   "20",  "--max-attempts", "1000"};
  auto start_worker = [&](const std::string& endpoint, const std::string& id) {
    ChildIo io;
    io.stdout_path = io.stderr_path = root + "/" + id + ".log";
    return std::make_unique<Child>(
        std::vector<std::string>{MATSCAN_WORKER_PATH, "--coordinator", endpoint, "--id", id,
                                 "--slots", "2", "--heartbeat-ms", "200", "--cache-dir",
                                 root + "/cache-" + id, "--cache-mb", "64"},
        io);
  };
  auto start_upload = [&](const std::string& endpoint, const std::string& name) {
    const std::string capture = MakeCapture(root + "/captures", name, 6, 200000, 77);
    ChildIo io;
    io.stdout_path = io.stderr_path = root + "/submit-" + name + ".log";
    return std::make_unique<Child>(
        std::vector<std::string>{MATSCAN_CLI_PATH, "submit", "--coordinator", endpoint, "--batch",
                                 "full", "--timeout-ms", "120000", capture},
        io);
  };

  // (a) The database.
  {
    const std::string data = root + "/db-data";
    std::vector<std::string> capped = flags;
    capped.insert(capped.end(), {"--max-db-mb", "1"});
    auto coordinator = std::make_unique<CoordinatorProcess>(data, capped);
    const std::string endpoint = coordinator->endpoint();
    Peer client(endpoint);
    int64_t acknowledged = 0;
    std::optional<Envelope> refused;
    // Filled with tasks of 160 KB a request until one is refused, then
    // packed with single small ones until even a 10-byte task is: nothing
    // else writes meanwhile (the worker comes later), so the file's pages are
    // the same from run to run.
    uint64_t id = 0;
    for (const auto& [count, pad] :
         std::vector<std::pair<int, size_t>>{{20, 8000}, {1, 2000}, {1, 200}, {1, 10}}) {
      for (bool full = false; !full && id < 2000;) {
        Envelope e;
        SubmitTasks* s = e.mutable_submit_tasks();
        s->set_request_id(++id);
        s->set_kind("noop");
        for (int i = 0; i < count; ++i) s->add_inputs(PaddedNoop(pad));
        std::optional<Envelope> r = client.Request(e, id);
        ASSERT_TRUE(r) << "no reply to SUBMIT_TASKS: " << ReadFileToString(data + ".stderr");
        if (r->has_done()) {
          acknowledged += r->done().tasks_changed();
        } else {
          ASSERT_TRUE(r->has_error()) << r->DebugString();
          ASSERT_EQ(r->error().code(), Error::STORAGE_FULL) << r->DebugString();
          EXPECT_NE(r->error().message().find("matscan.db is full (--max-db-mb 1)"),
                    std::string::npos)
              << r->error().message();
          if (!refused) refused = e;
          full = true;
        }
      }
    }
    ASSERT_TRUE(refused) << "the database never filled up";
    const int64_t refusals_before = Counter(endpoint, "storage_full_refused");
    ++t.faults;
    ++t.db_full;
    // An upload into the full database: its frames arrive (the blob store has
    // room), its SUBMIT is refused, and `matscan submit` waits and sends it
    // again (storage_full_refused counts only what is refused to a peer, not
    // the coordinator's own writes undone and retried).
    auto upload = start_upload(endpoint, "db-full-capture");
    ASSERT_TRUE(
        WaitUntil([&] { return Counter(endpoint, "storage_full_refused") >= refusals_before + 3; },
                  std::chrono::seconds(120)));
    EXPECT_TRUE(coordinator->Alive()) << ReadFileToString(data + ".stderr");
    EXPECT_TRUE(upload->Alive()) << "the upload gave up: "
                                 << ReadFileToString(root + "/submit-db-full-capture.log");
    EXPECT_EQ(QueryInt(data + "/matscan.db", "SELECT count(*) FROM captures"), 0);
    // What was acknowledged is there; the refused requests changed nothing.
    EXPECT_EQ(QueryInt(data + "/matscan.db", "SELECT count(*) FROM tasks WHERE kind = 'noop'"),
              acknowledged);
    refusals = static_cast<int>(Counter(endpoint, "storage_full_refused"));
    EXPECT_EQ(coordinator->Terminate(), 0)
        << "the coordinator did not stop cleanly on a full database";
    // Room again: a larger limit. The peers send again what was refused.
    std::vector<std::string> larger = flags;
    larger.insert(larger.end(), {"--max-db-mb", "256"});
    coordinator = std::make_unique<CoordinatorProcess>(data, larger, endpoint);
    auto worker = start_worker(endpoint, "db-worker");
    std::optional<Envelope> r = client.Request(*refused, refused->submit_tasks().request_id());
    ASSERT_TRUE(r && r->has_done()) << (r ? r->DebugString() : "no reply");
    acknowledged += r->done().tasks_changed();
    EXPECT_EQ(upload->Wait(), 0) << ReadFileToString(root + "/submit-db-full-capture.log");
    ASSERT_TRUE(WaitUntil(
        [&] {
          return QueryInt(data + "/matscan.db",
                          "SELECT count(*) FROM tasks WHERE kind = 'noop' AND state = 'DONE'") ==
                 acknowledged;
        },
        std::chrono::seconds(240)))
        << "the tasks did not finish";
    worker->Terminate(std::chrono::seconds(10));
    EXPECT_EQ(coordinator->Terminate(), 0);
    CheckStored(data, acknowledged, {"db-full-capture"}, &t);
  }

  // (b) The blob store on a full filesystem.
  {
    TmpfsMount mount(root + "/mnt", "4m", root + "/mount.log");
    if (!mount.mounted()) {
      std::printf(
          "faults (storage): the full blob store part skipped: cannot mount a tmpfs (needs root): "
          "%s\n",
          ReadFileToString(root + "/mount.log").c_str());
    } else {
      const std::string data = root + "/blob-data";
      std::filesystem::create_directories(data);
      // blobs/ and incoming/ on the tmpfs (one filesystem: a blob is renamed
      // from one to the other), the database beside them on the disk.
      for (const char* d : {"blobs", "incoming"}) {
        std::filesystem::create_directories(root + "/mnt/" + d);
        std::filesystem::create_directory_symlink(root + "/mnt/" + d, data + "/" + d);
      }
      auto coordinator = std::make_unique<CoordinatorProcess>(data, flags);
      const std::string endpoint = coordinator->endpoint();
      {
        std::ofstream filler(root + "/mnt/filler", std::ios::binary);
        const std::string block(1 << 16, 'f');
        while (filler.write(block.data(), block.size())) {
        }
      }
      auto upload = start_upload(endpoint, "blob-full-capture");
      ASSERT_TRUE(WaitUntil([&] { return Counter(endpoint, "storage_full_refused") >= 2; },
                            std::chrono::seconds(120)))
          << ReadFileToString(data + ".stderr");
      ++t.faults;
      ++t.blob_full;
      EXPECT_TRUE(coordinator->Alive()) << ReadFileToString(data + ".stderr");
      EXPECT_TRUE(upload->Alive())
          << "the upload gave up: " << ReadFileToString(root + "/submit-blob-full-capture.log");
      EXPECT_EQ(QueryInt(data + "/matscan.db", "SELECT count(*) FROM blobs"), 0)
          << "a partial blob was recorded";
      refusals += static_cast<int>(Counter(endpoint, "storage_full_refused"));
      std::filesystem::remove(root + "/mnt/filler");
      EXPECT_EQ(upload->Wait(), 0) << ReadFileToString(root + "/submit-blob-full-capture.log");
      EXPECT_TRUE(std::filesystem::is_empty(root + "/mnt/incoming"))
          << "an upload's temporary file was left in incoming/";
      EXPECT_EQ(coordinator->Terminate(), 0);
      CheckStored(data, 0, {"blob-full-capture"}, &t);
    }
  }
  std::printf(
      "faults (storage): 1 round, %d faults injected (%d database full at --max-db-mb, %d blob "
      "store on a "
      "full "
      "filesystem; %d requests refused (storage_full_refused)); %lld tasks and %lld "
      "captures acknowledged; captures lost "
      "%lld, results "
      "lost %lld, duplicates %lld\n",
      t.faults, t.db_full, t.blob_full, refusals, static_cast<long long>(t.tasks),
      static_cast<long long>(t.captures), static_cast<long long>(t.captures_lost),
      static_cast<long long>(t.results_lost), static_cast<long long>(t.duplicates));
  EXPECT_EQ(t.captures_lost, 0);
  EXPECT_EQ(t.results_lost, 0);
  EXPECT_EQ(t.duplicates, 0);
  std::filesystem::remove_all(root);
}

}  // namespace
}  // namespace matscan::testing
