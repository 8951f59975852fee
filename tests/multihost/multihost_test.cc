// Many machines on one box: every host a Linux network namespace of its own
// (ms<pid>-coord, -w1, -w2, -rig), each joined by a veth pair to a bridge in
// a namespace of the test's (ms<pid>-br), private addresses 10.231.X.0/24.
// The real matscan-coordinator binds its private address with CURVE keys on;
// a real matscan-worker runs on each worker host; the rig host runs the
// simulated rig on its own loopback and the agent, which uploads each capture
// to the coordinator's address. A batch completes, then four faults, one
// object in flight each:
//   (a) a worker's cable pulled for 1 s, shorter than the liveness: nothing is
//       lost, its lease is not re-issued, it carries on;
//   (b) a worker's cable pulled for longer than the liveness: its lease is
//       re-issued to the other worker, its late result (if it sends one) is
//       stale, every task has exactly one result;
//   (c) a worker host lost for good (its worker killed mid-task, its
//       namespace deleted): the batch completes on the other;
//   (d) the coordinator's host restarted (SIGKILL with a lease in flight, its
//       cable down and up, the same address and data dir): the batch resumes
//       and no DONE task runs again.
// After each, the coordinator's database is checked. Every namespace is
// removed at the end, also when a check fails. Skipped where namespaces
// cannot be made (not root, no CAP_NET_ADMIN, no iproute2).

#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <regex>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "tests/child_process.h"
#include "tests/coordinator/database_query.h"

namespace matscan::testing {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;
using std::chrono::seconds;

// Both sides: a message every 500 ms, dead after 6 missed (3 s). A pulled
// cable of 1 s stays well inside that even when the last message before it
// is 500 ms old and TCP's retransmission backoff delays the first one after.
const char kHeartbeatMs[] = "500";
const char kLiveness[] = "6";
const int kPort = 5600;
// Small captures, yet tasks long enough to be caught in flight.
const char kSize[] = "320x240";

std::string ReadAll(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string Tail(const std::string& path, size_t n = 2000) {
  const std::string s = ReadAll(path);
  return path + ":\n" + (s.size() > n ? s.substr(s.size() - n) : s);
}

// The last non-empty line of a file (a program's one-line error).
std::string LastLine(const std::string& path) {
  std::istringstream lines(ReadAll(path));
  std::string line, last;
  while (std::getline(lines, line)) {
    if (!line.empty()) last = line;
  }
  return last;
}

std::string IpProgram() {
  for (const char* p : {"/usr/sbin/ip", "/sbin/ip", "/usr/bin/ip", "/bin/ip"}) {
    if (::access(p, X_OK) == 0) return p;
  }
  return "";
}

// Polls `done` every 20 ms until it holds or `limit` passes (a hang guard).
bool WaitFor(const std::function<bool()>& done, seconds limit) {
  const auto deadline = Clock::now() + limit;
  while (!done()) {
    if (Clock::now() > deadline) return false;
    std::this_thread::sleep_for(milliseconds(20));
  }
  return true;
}

// The namespaces of one run: a bridge and the hosts on it. Removes every
// namespace it made when it goes (their veth ends go with them).
class Hosts {
 public:
  Hosts(std::string ip, std::string prefix, std::string subnet, std::string log)
      : ip_(std::move(ip)), prefix_(std::move(prefix)), subnet_(std::move(subnet)), log_(std::move(log)) {}
  ~Hosts() {
    for (auto it = made_.rbegin(); it != made_.rend(); ++it) Ip({"netns", "del", *it});
  }
  Hosts(const Hosts&) = delete;
  Hosts& operator=(const Hosts&) = delete;

  // ip's exit code, its output appended to the log.
  int Ip(std::vector<std::string> args) const {
    args.insert(args.begin(), ip_);
    return RunToExit(args, log_);
  }
  void Must(const std::vector<std::string>& args) const {
    if (Ip(args) != 0) {
      std::string cmd = "ip";
      for (const std::string& a : args) cmd += " " + a;
      throw std::runtime_error(cmd + " failed: " + Tail(log_, 500));
    }
  }
  // Adds a namespace (and remembers it for removal); false if ip refuses.
  bool AddNamespace(const std::string& ns) {
    if (Ip({"netns", "add", ns}) != 0) return false;
    made_.push_back(ns);
    return true;
  }
  void MakeBridge() {
    if (!AddNamespace(Bridge())) throw std::runtime_error("ip netns add " + Bridge() + " failed");
    Must({"-n", Bridge(), "link", "add", "br0", "type", "bridge"});
    Must({"-n", Bridge(), "link", "set", "br0", "up"});
  }
  // A host `name` at subnet.octet: its namespace, eth0 cabled to the bridge
  // (the bridge's end is v-NAME), its loopback up. Its address.
  std::string AddHost(const std::string& name, int octet) {
    const std::string ns = Namespace(name);
    if (!AddNamespace(ns)) throw std::runtime_error("ip netns add " + ns + " failed");
    Must({"-n", Bridge(), "link", "add", "v-" + name, "type", "veth", "peer", "name", "eth0", "netns", ns});
    Must({"-n", Bridge(), "link", "set", "v-" + name, "master", "br0", "up"});
    Must({"-n", ns, "link", "set", "lo", "up"});
    const std::string address = subnet_ + "." + std::to_string(octet);
    Must({"-n", ns, "addr", "add", address + "/24", "dev", "eth0"});
    Must({"-n", ns, "link", "set", "eth0", "up"});
    return address;
  }
  // The host's cable at the bridge: a partition while it is down.
  void Cable(const std::string& name, bool up) {
    Must({"-n", Bridge(), "link", "set", "v-" + name, up ? "up" : "down"});
  }
  // The host gone for good (its processes must be gone already).
  void Remove(const std::string& name) {
    Must({"netns", "del", Namespace(name)});
    made_.erase(std::find(made_.begin(), made_.end(), Namespace(name)));
  }
  bool Exists(const std::string& name) const { return fs::exists("/run/netns/" + Namespace(name)); }
  // argv run inside the host's namespace: ip execs it, so the child's pid is
  // the program's.
  std::vector<std::string> Exec(const std::string& name, std::vector<std::string> argv) const {
    argv.insert(argv.begin(), {ip_, "netns", "exec", Namespace(name)});
    return argv;
  }
  std::string Namespace(const std::string& name) const { return prefix_ + "-" + name; }
  std::string Bridge() const { return prefix_ + "-br"; }
  const std::vector<std::string>& made() const { return made_; }

 private:
  std::string ip_, prefix_, subnet_, log_;
  std::vector<std::string> made_;
};

// The lines `ip ARGS` prints.
std::vector<std::string> IpLines(const std::string& ip, std::vector<std::string> args) {
  const std::string out = fs::temp_directory_path() / ("matscan_multihost_ip_" + std::to_string(::getpid()));
  ChildIo io;
  io.stdout_path = out;
  args.insert(args.begin(), ip);
  Child(args, io).Wait();
  std::istringstream text(ReadAll(out));
  fs::remove(out);
  std::vector<std::string> lines;
  for (std::string line; std::getline(text, line);) lines.push_back(line);
  return lines;
}

// What a run of this test that was SIGKILLed left (its pid no longer
// running): the programs in its namespaces ms<PID>-... (started by it),
// the namespaces and its folder. Removed, so they cannot pile up.
void RemoveAbandoned(const std::string& ip, const std::string& log) {
  const std::regex ours(R"(^(ms([0-9]+)-(br|coord|w1|w2|rig|probe))\b.*)");
  for (const std::string& line : IpLines(ip, {"netns", "list"})) {
    std::smatch m;
    if (!std::regex_match(line, m, ours)) continue;
    const pid_t run = static_cast<pid_t>(std::stol(m[2]));
    if (run == ::getpid() || ::kill(run, 0) == 0 || errno != ESRCH) continue;
    for (const std::string& pid : IpLines(ip, {"netns", "pids", m[1]})) {
      if (!pid.empty()) ::kill(static_cast<pid_t>(std::stol(pid)), SIGKILL);
    }
    RunToExit({ip, "netns", "del", m[1]}, log);
    fs::remove_all(fs::temp_directory_path() / ("matscan_multihost_" + std::to_string(run)));
  }
}

struct Lease {
  int64_t task = 0, attempt = 0;
  std::string worker, kind;
};

class MultiHost : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = (fs::temp_directory_path() / ("matscan_multihost_" + std::to_string(::getpid()))).string();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    ip_ = IpProgram();
    if (ip_.empty()) GTEST_SKIP() << "multihost: no `ip` (iproute2) on this machine: cannot make hosts as network namespaces";
    RemoveAbandoned(ip_, log());
    const std::string prefix = "ms" + std::to_string(::getpid());
    // The subnet only has to be unique on the bridge of this run; varied anyway.
    subnet_ = "10.231." + std::to_string(10 + ::getpid() % 240);
    hosts_ = std::make_unique<Hosts>(ip_, prefix, subnet_, log());
    if (!hosts_->AddNamespace(prefix + "-probe")) {
      GTEST_SKIP() << "multihost: `ip netns add` refused (needs root or CAP_NET_ADMIN): " << LastLine(log());
    }
    hosts_->Remove("probe");
  }
  void TearDown() override {
    // Processes first (each stopped by its own pid), then the namespaces.
    if (coordinator_) coordinator_->Kill();
    sim_.reset();
    workers_.clear();
    coordinator_.reset();
    hosts_.reset();
    if (HasFailure()) {
      std::printf("multihost: logs kept in %s\n", dir_.c_str());
    } else {
      fs::remove_all(dir_);
    }
  }

  std::string log() const { return dir_ + "/log.txt"; }
  std::string data() const { return dir_ + "/data"; }
  std::string db() const { return data() + "/matscan.db"; }
  std::string server_pub() const { return data() + "/keys/coordinator.pub"; }
  std::string key(const std::string& name) const { return dir_ + "/" + name + ".key"; }
  std::string endpoint() const { return "tcp://" + coordinator_address_ + ":" + std::to_string(kPort); }

  void Cli(std::vector<std::string> args) {
    args.insert(args.begin(), MATSCAN_CLI_PATH);
    ASSERT_EQ(RunToExit(args, log()), 0) << args[1] << " " << args[2] << ": " << Tail(log());
  }

  // A program in `host`, stdout to `out` (appended) and stderr to `err`.
  std::unique_ptr<Child> Start(const std::string& host, std::vector<std::string> argv, const std::string& out,
                               const std::string& err) {
    ChildIo io;
    io.stdout_path = out;
    io.stderr_path = err;
    io.append = true;
    return std::make_unique<Child>(hosts_->Exec(host, std::move(argv)), io);
  }

  // The coordinator on its host's address (the same one every time).
  void StartCoordinator() {
    const std::string out = dir_ + "/coordinator" + std::to_string(++coordinator_starts_) + ".out";
    coordinator_ = Start("coord",
                         {MATSCAN_COORDINATOR_PATH, "--data", data(), "--bind", endpoint(), "--curve",
                          "--heartbeat-ms", kHeartbeatMs, "--liveness", kLiveness, "--backoff-ms", "100"},
                         out, dir_ + "/coordinator.log");
    ASSERT_TRUE(WaitFor([&] { return ReadAll(out).find("coordinator ") != std::string::npos || !coordinator_->Alive(); },
                        seconds(60)))
        << Tail(dir_ + "/coordinator.log");
    ASSERT_EQ(ReadAll(out).rfind("coordinator " + endpoint() + "\n", 0), 0u) << ReadAll(out) << Tail(dir_ + "/coordinator.log");
    // ip netns exec execs the program: the pid we stop is the coordinator's.
    std::error_code ec;
    ASSERT_EQ(fs::read_symlink("/proc/" + std::to_string(coordinator_->pid()) + "/exe", ec),
              fs::canonical(MATSCAN_COORDINATOR_PATH))
        << "the child is not the coordinator itself";
  }

  void StartWorker(const std::string& name) {
    workers_[name] = Start(name,
                           {MATSCAN_WORKER_PATH, "--coordinator", endpoint(), "--id", name, "--slots", "1",
                            "--heartbeat-ms", kHeartbeatMs, "--liveness", kLiveness, "--cache-dir",
                            dir_ + "/cache-" + name, "--cache-mb", "256", "--server-key", server_pub(), "--key",
                            key(name)},
                           dir_ + "/" + name + ".log", dir_ + "/" + name + ".log");
  }

  // STATUS's counters, asked by `matscan status --json` from the rig host.
  std::map<std::string, uint64_t> Counters() {
    const std::string out = dir_ + "/status.json";
    fs::remove(out);
    std::unique_ptr<Child> cli = Start("rig",
                                       {MATSCAN_CLI_PATH, "status", "--coordinator", endpoint(), "--server-key",
                                        server_pub(), "--key", key("operator"), "--json"},
                                       out, log());
    if (cli->Wait() != 0) throw std::runtime_error("matscan status failed: " + Tail(log()));
    const std::string json = ReadAll(out);
    const size_t begin = json.find("\"counters\":["), end = json.find(']', begin);
    if (begin == std::string::npos || end == std::string::npos)
      throw std::runtime_error(out + ": no counters in " + json);
    std::map<std::string, uint64_t> counters;
    const std::string list = json.substr(begin, end - begin);
    const std::regex pair(R"re(\{"name":"([a-z_]+)","value":"([0-9]+)"\})re");
    for (auto it = std::sregex_iterator(list.begin(), list.end(), pair); it != std::sregex_iterator(); ++it) {
      counters[(*it)[1]] = std::stoull((*it)[2]);
    }
    return counters;
  }

  // One object captured on the rig host (the simulator on its loopback) and
  // uploaded by the agent to the coordinator's address. Its simulator is
  // stopped at the next scan: the fault comes first, while the object's
  // first tasks run.
  void Scan(const std::string& scene) {
    if (sim_) sim_->Terminate(seconds(30));
    const int n = static_cast<int>(objects_.size());
    const std::string base = dir_ + "/" + scene;
    const std::string modbus = "127.0.0.1:" + std::to_string(1502 + n), camera = "tcp://127.0.0.1:" + std::to_string(5555 + n);
    std::unique_ptr<Child>& sim = sim_;
    sim = Start("rig",
              {MATSCAN_RIG_SIM_PATH, "--scene", std::string(MATSCAN_SOURCE_DIR) + "/rig_agent/sim/scenes/" + scene + ".txtpb",
               "--size", kSize, "--time-scale", "0.02", "--modbus", modbus, "--camera", camera,
               "--write-calibration", base + ".cal.txtpb"},
              base + ".sim.out", base + ".sim.log");
    ASSERT_TRUE(WaitFor(
        [&] {
          const std::string s = ReadAll(base + ".sim.out");
          return (s.find("modbus ") != std::string::npos && s.find("camera ") != std::string::npos) || !sim->Alive();
        },
        seconds(60)));
    ASSERT_TRUE(sim->Alive()) << Tail(base + ".sim.log");
    std::unique_ptr<Child> agent =
        Start("rig",
              {MATSCAN_RIG_AGENT_PATH, "--rig", modbus, "--camera", camera, "--plan", dir_ + "/plan.txtpb",
               "--calibration", base + ".cal.txtpb", "--object", scene, "--spool", dir_ + "/spool", "--coordinator",
               endpoint(), "--batch", "night", "--server-key", server_pub(), "--key", key("agent")},
              base + ".agent.log", base + ".agent.log");
    const int rc = agent->Wait();
    ASSERT_EQ(rc, 0) << Tail(base + ".agent.log");
    ASSERT_NE(ReadAll(base + ".agent.log").find("uploaded " + scene), std::string::npos) << Tail(base + ".agent.log");
    objects_.push_back(scene);
  }

  int64_t Count(const std::string& sql) { return QueryInt(db(), sql); }
  bool AllFinished() {
    return Count("SELECT count(*) FROM objects WHERE state <> 'ACTIVE'") == static_cast<int64_t>(objects_.size());
  }
  void WaitForBatch(const std::string& fault) {
    ASSERT_TRUE(WaitFor([&] { return AllFinished(); }, seconds(240)))
        << fault << ": the batch did not finish: "
        << QueryText(db(), "SELECT group_concat(name || ' ' || state, ', ') FROM objects") << "\n"
        << Tail(dir_ + "/coordinator.log");
  }

  // The most recently started lease of one of `workers`, if any.
  std::optional<Lease> NewestLease(const std::set<std::string>& workers) {
    for (const auto& row : QueryRows(db(), "SELECT id, attempt, lease_owner, kind FROM tasks WHERE state = 'LEASED' "
                                           "ORDER BY started_ms DESC, id DESC")) {
      const std::string worker = row[2].substr(0, row[2].find('/'));
      if (workers.count(worker)) return Lease{std::stoll(row[0]), std::stoll(row[1]), worker, row[3]};
    }
    return std::nullopt;
  }
  bool StillHeld(const Lease& l) {
    const auto rows = QueryRows(db(), "SELECT state, attempt, lease_owner FROM tasks WHERE id = " + std::to_string(l.task));
    return rows.size() == 1 && rows[0][0] == "LEASED" && rows[0][1] == std::to_string(l.attempt) &&
           rows[0][2].rfind(l.worker + "/", 0) == 0;
  }
  // A lease caught in flight: `hold` is applied to the worker holding the
  // newest lease (its cable pulled, or the process stopped), and kept if the
  // lease is still that worker's 100 ms later (a result it sent just before
  // has been committed by then); else `release` and try again while the
  // batch runs.
  std::optional<Lease> Catch(const std::set<std::string>& workers, const std::function<void(const std::string&)>& hold,
                             const std::function<void(const std::string&)>& release) {
    const auto deadline = Clock::now() + seconds(240);
    while (Clock::now() < deadline && !AllFinished()) {
      const std::optional<Lease> l = NewestLease(workers);
      if (!l) {
        std::this_thread::sleep_for(milliseconds(10));
        continue;
      }
      hold(l->worker);
      std::this_thread::sleep_for(milliseconds(100));
      if (StillHeld(*l)) return l;
      release(l->worker);
    }
    return std::nullopt;
  }
  std::string TaskState(int64_t task) {
    return QueryText(db(), "SELECT state || ' ' || attempt FROM tasks WHERE id = " + std::to_string(task));
  }
  int64_t AttemptOf(int64_t task) { return Count("SELECT attempt FROM tasks WHERE id = " + std::to_string(task)); }

  // DONE tasks by id: their attempt and finish time, which never change again.
  std::map<int64_t, std::string> DoneTasks() {
    std::map<int64_t, std::string> done;
    for (const auto& row : QueryRows(db(), "SELECT id, attempt || ' ' || finished_ms || ' ' || hex(output) "
                                           "FROM tasks WHERE state = 'DONE'")) {
      done[std::stoll(row[0])] = row[1];
    }
    return done;
  }

  // The database after a fault: sound, every object DONE with one result,
  // every task DONE once, every capture acknowledged, and no DONE task of
  // before run again. Counts what was lost and duplicated.
  void CheckDatabase(const std::string& fault) {
    SCOPED_TRACE(fault);
    const int64_t objects = static_cast<int64_t>(objects_.size());
    EXPECT_EQ(QueryText(db(), "PRAGMA integrity_check"), "ok");
    EXPECT_EQ(Count("SELECT count(*) FROM objects"), objects);
    const int64_t done_objects = Count(
        "SELECT count(*) FROM objects o WHERE o.state = 'DONE' AND EXISTS (SELECT 1 FROM object_results r WHERE "
        "r.object_id = o.id)");
    EXPECT_EQ(done_objects, objects) << QueryText(db(), "SELECT group_concat(name || ' ' || state, ', ') FROM objects");
    lost_ = std::max<int64_t>(lost_, objects - done_objects);
    const int64_t results = Count("SELECT count(*) FROM object_results");
    EXPECT_EQ(results, objects);
    EXPECT_EQ(Count("SELECT count(DISTINCT object_id) FROM object_results"), objects);
    EXPECT_EQ(Count("SELECT count(*) FROM captures"), objects) << "captures acknowledged != objects submitted";
    EXPECT_EQ(Count("SELECT count(*) FROM captures c JOIN objects o ON o.id = c.object_id"), objects);
    const int64_t tasks = Count("SELECT count(*) FROM tasks");
    const int64_t done = Count("SELECT count(*) FROM tasks WHERE state = 'DONE'");
    const int64_t distinct = Count("SELECT count(*) FROM (SELECT DISTINCT object_id, kind, input FROM tasks)");
    EXPECT_GT(tasks, 0);
    EXPECT_EQ(done, tasks) << QueryText(db(), "SELECT group_concat(id || ' ' || kind || ' ' || state, ', ') FROM tasks "
                                              "WHERE state <> 'DONE'");
    EXPECT_EQ(done, distinct) << "a task of an object planned twice";
    // Every result is a stored output: one per task.
    EXPECT_EQ(Count("SELECT count(*) FROM tasks WHERE state = 'DONE' AND output IS NULL"), 0);
    int64_t rerun = 0;
    const std::map<int64_t, std::string> now = DoneTasks();
    for (const auto& [task, what] : done_before_) {
      const auto it = now.find(task);
      if (it == now.end() || it->second != what) {
        ++rerun;
        ADD_FAILURE() << "task " << task << " was DONE (" << what << ") and changed: " << TaskState(task);
      }
    }
    duplicated_ = std::max<int64_t>(duplicated_, (tasks - distinct) + (results - objects > 0 ? results - objects : 0) + rerun);
    done_before_ = now;
  }

  std::string dir_, ip_, subnet_, coordinator_address_;
  std::unique_ptr<Hosts> hosts_;
  std::unique_ptr<Child> coordinator_, sim_;
  std::map<std::string, std::unique_ptr<Child>> workers_;
  std::vector<std::string> objects_;
  std::map<int64_t, std::string> done_before_;
  int coordinator_starts_ = 0;
  int64_t lost_ = 0, duplicated_ = 0;
};

TEST_F(MultiHost, BatchSurvivesPartitionsALostHostAndACoordinatorRestart) {
  const auto t0 = Clock::now();
  hosts_->MakeBridge();
  coordinator_address_ = hosts_->AddHost("coord", 1);
  hosts_->AddHost("w1", 11);
  hosts_->AddHost("w2", 12);
  hosts_->AddHost("rig", 21);

  // Keys: the coordinator's pair in its data dir; one pair per client host,
  // each public key allowed by name.
  fs::create_directories(data());
  ASSERT_NO_FATAL_FAILURE(Cli({"keys", "generate", "--data", data()}));
  for (const std::string name : {"w1", "w2", "agent", "operator"}) {
    ASSERT_NO_FATAL_FAILURE(Cli({"keys", "generate", "--out", dir_ + "/" + name}));
    ASSERT_NO_FATAL_FAILURE(Cli({"keys", "allow", "--data", data(), "--pub", dir_ + "/" + name + ".pub", "--name", name}));
  }
  ASSERT_NO_FATAL_FAILURE(Cli({"train", "import", "--default", "--db", db()}));
  // A small plan: four angles, two lights, the gray code.
  std::ofstream(dir_ + "/plan.txtpb") << "angles_deg: [0, 90, 180, 270]\nlights { light: 1 level: 1000 }\n"
                                         "lights { light: 4 level: 1000 }\n";
  ASSERT_NO_FATAL_FAILURE(StartCoordinator());
  StartWorker("w1");
  StartWorker("w2");
  ASSERT_TRUE(WaitFor([&] { return Counters()["workers_ready"] == 2; }, seconds(60)))
      << "the workers did not join: " << Tail(dir_ + "/w1.log") << Tail(dir_ + "/w2.log");
  const auto cable = [&](bool up) { return [&, up](const std::string& w) { hosts_->Cable(w, up); }; };
  const auto signal = [&](int sig) { return [&, sig](const std::string& w) { workers_.at(w)->Signal(sig); }; };

  // (a) The batch of two objects; while the second is analysed a worker's
  // cable is pulled for 1 s: shorter than the liveness, so nothing is lost.
  {
    auto before = Counters();  // nothing changes them but the fault
    ASSERT_NO_FATAL_FAILURE(Scan("mug"));
    ASSERT_NO_FATAL_FAILURE(Scan("orange"));
    const std::optional<Lease> l = Catch({"w1", "w2"}, cable(false), cable(true));
    ASSERT_TRUE(l) << "(a): no lease of a worker caught in flight";
    std::this_thread::sleep_for(milliseconds(900));
    hosts_->Cable(l->worker, true);
    ASSERT_NO_FATAL_FAILURE(WaitForBatch("(a)"));
    auto after = Counters();
    EXPECT_EQ(after["workers_ready"], before["workers_ready"]) << "(a): a worker had to reconnect";
    EXPECT_EQ(after["workers_lost"], before["workers_lost"]) << "(a): a worker was declared lost";
    EXPECT_EQ(after["leases_lost"], before["leases_lost"]);
    EXPECT_EQ(TaskState(l->task), "DONE " + std::to_string(l->attempt))
        << "(a): the " << l->kind << " task " << l->worker << " held through the partition was re-issued";
    CheckDatabase("(a) a partition shorter than the liveness");
  }

  // (b) A cable pulled for longer than the liveness: the lease is re-issued
  // to the other worker; when the cable is back the worker rejoins and a late
  // result of its old attempt changes nothing.
  uint64_t late_results = 0;
  {
    auto before = Counters();
    ASSERT_NO_FATAL_FAILURE(Scan("starfruit"));
    const std::optional<Lease> l = Catch({"w1", "w2"}, cable(false), cable(true));
    ASSERT_TRUE(l) << "(b): no lease of a worker caught in flight";
    const bool reissued = WaitFor([&] { return AttemptOf(l->task) > l->attempt; }, seconds(120));
    hosts_->Cable(l->worker, true);
    ASSERT_TRUE(reissued) << "(b): the lease of task " << l->task << " was not re-issued: " << TaskState(l->task);
    EXPECT_TRUE(WaitFor([&] { return Counters()["workers_ready"] > before["workers_ready"]; }, seconds(120)))
        << "(b): " << l->worker << " did not rejoin: " << Tail(dir_ + "/" + l->worker + ".log");
    ASSERT_NO_FATAL_FAILURE(WaitForBatch("(b)"));
    auto after = Counters();
    EXPECT_GT(after["workers_lost"], before["workers_lost"]);
    EXPECT_GT(after["leases_lost"], before["leases_lost"]);
    late_results = after["results_stale"] - before["results_stale"];
    EXPECT_EQ(TaskState(l->task).rfind("DONE ", 0), 0u) << TaskState(l->task);
    EXPECT_GT(AttemptOf(l->task), l->attempt);
    CheckDatabase("(b) a partition longer than the liveness");
  }

  // (c) A worker host lost for good mid-task: its worker stopped while it
  // holds a lease, its cable pulled, the worker killed, its namespace
  // deleted. The other finishes.
  std::string survivor;
  {
    auto before = Counters();
    ASSERT_NO_FATAL_FAILURE(Scan("wooden_toy"));
    const std::optional<Lease> l = Catch({"w1", "w2"}, signal(SIGSTOP), signal(SIGCONT));
    ASSERT_TRUE(l) << "(c): no lease of a worker caught in flight";
    // A host that dies says nothing: no FIN from its kernel reaches the
    // coordinator, which must find it gone by the liveness.
    hosts_->Cable(l->worker, false);
    EXPECT_EQ(workers_.at(l->worker)->Kill(), 128 + SIGKILL);
    workers_.erase(l->worker);
    hosts_->Remove(l->worker);
    EXPECT_FALSE(hosts_->Exists(l->worker));
    survivor = l->worker == "w1" ? "w2" : "w1";
    ASSERT_NO_FATAL_FAILURE(WaitForBatch("(c)"));
    auto after = Counters();
    EXPECT_GT(after["workers_lost"], before["workers_lost"]);
    EXPECT_GT(AttemptOf(l->task), l->attempt) << "(c): the lost worker's task was not re-issued";
    EXPECT_EQ(Count("SELECT count(*) FROM workers WHERE worker_id = '" + l->worker + "' AND state = 'GONE'"), 1);
    CheckDatabase("(c) a worker host lost for good");
  }

  // (d) The coordinator's host restarted while the survivor holds a lease:
  // SIGKILL, its cable down and up, started again on the same address and
  // data dir. The lease comes back (adopted or re-issued), the batch resumes,
  // no DONE task runs again.
  ASSERT_NO_FATAL_FAILURE(Scan("shoe"));
  {
    const std::optional<Lease> l = Catch({survivor}, signal(SIGSTOP), signal(SIGCONT));
    ASSERT_TRUE(l) << "(d): no lease of " << survivor << " caught in flight";
    EXPECT_EQ(coordinator_->Kill(), 128 + SIGKILL);
    workers_.at(survivor)->Signal(SIGCONT);
    EXPECT_TRUE(StillHeld(*l)) << "the lease stays in the database";
    done_before_ = DoneTasks();
    EXPECT_GT(done_before_.size(), 0u);
    hosts_->Cable("coord", false);
    std::this_thread::sleep_for(seconds(1));
    hosts_->Cable("coord", true);
    ASSERT_NO_FATAL_FAILURE(StartCoordinator());
    ASSERT_NO_FATAL_FAILURE(WaitForBatch("(d)"));
    auto after = Counters();
    EXPECT_GE(after["leases_adopted"] + after["leases_lost"], 1u) << "(d): the lease in flight was not recovered";
    EXPECT_GE(after["results_accepted"], 1u) << "(d): the batch did not resume on the restarted coordinator";
    EXPECT_EQ(TaskState(l->task).rfind("DONE ", 0), 0u) << TaskState(l->task);
    CheckDatabase("(d) the coordinator's host restarted");
  }

  EXPECT_EQ(sim_->Terminate(seconds(30)), 0);
  for (auto& [name, w] : workers_) EXPECT_EQ(w->Terminate(seconds(20)), 0) << name;
  workers_.clear();
  EXPECT_EQ(coordinator_->Terminate(seconds(20)), 0);
  coordinator_.reset();
  const double wall = std::chrono::duration<double>(Clock::now() - t0).count();
  std::printf("multihost: 4 faults, %zu objects, %lld lost, %lld duplicated (%llu late results ignored, %.0f s)\n",
              objects_.size(), static_cast<long long>(lost_), static_cast<long long>(duplicated_),
              static_cast<unsigned long long>(late_results), wall);
  std::fflush(stdout);
  EXPECT_EQ(lost_, 0);
  EXPECT_EQ(duplicated_, 0);
}

}  // namespace
}  // namespace matscan::testing
