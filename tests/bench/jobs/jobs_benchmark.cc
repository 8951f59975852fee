// The job system's throughput and overheads, with the real programs on
// loopback: no-op tasks through matscan-coordinator and matscan-worker
// processes, every transition durable (synchronous=FULL, group commit).
// Prints: tasks/s with 1 and 2 workers, the coordinator's CPU time per task,
// a dead worker's task re-issue delay, how long a restart with many task rows
// takes to resume dispatch and a STATUS with them, and the upload throughput
// of a 64 MB blob against the same bytes through a bare DEALER/ROUTER pair and
// written to a file.
//
// Then the peers on the same machine in the same run: Celery 5 + Redis
// (task_acks_late) and Dask distributed, 2 worker processes (peers.py).
//
// usage: matscan_jobs_benchmark [--tasks N] [--rows N] [--prefetch N] [--peer-tasks N (0: no
// peers)] [--upload-mb N (0: none)] [--only-upload]

#include <fcntl.h>
#include <sys/resource.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <random>
#include <sstream>
#include <thread>

#include "coordinator/client_connection.h"
#include "storage/checksum.h"
#include "tests/bench/goal.h"
#include "tests/bench/jobs/proc_stats.h"
#include "tests/child_process.h"
#include "tests/coordinator/coordinator_process.h"

using namespace matscan;
using namespace matscan::testing;
using matscan::bench::CpuSeconds;
using matscan::bench::StatusKb;
using Clock = std::chrono::steady_clock;

namespace {

uint64_t g_request = 1;
int g_prefetch = 16;

void SubmitNoops(Peer& client, int n) {
  for (int done = 0; done < n;) {
    const int batch = std::min(5000, n - done);
    Envelope e;
    SubmitTasks* s = e.mutable_submit_tasks();
    const uint64_t id = g_request++;
    s->set_request_id(id);
    s->set_kind("noop");
    for (int i = 0; i < batch; ++i) s->add_inputs("");
    std::optional<Envelope> r = client.Request(e, id);
    if (!r || !r->has_done()) throw std::runtime_error("SUBMIT_TASKS failed");
    done += batch;
  }
}

uint64_t Done(Peer& client) {
  Envelope e;
  const uint64_t id = g_request++;
  e.mutable_status()->set_request_id(id);
  std::optional<Envelope> r = client.Request(e, id);
  if (!r || !r->has_status_reply()) throw std::runtime_error("STATUS failed");
  for (const Counter& c : r->status_reply().tasks_by_state()) {
    if (c.name() == "DONE") return c.value();
  }
  return 0;
}

struct Run {
  double seconds = 0, coordinator_cpu = 0;
  uint64_t turns = 0;
};

// n no-op tasks through `workers` worker processes of one slot each.
Run Throughput(int workers, int n, const std::string& root) {
  TempDir dir;
  CoordinatorProcess coordinator(dir.path() + "/data", {});
  Peer client(coordinator.endpoint());
  SubmitNoops(client, n);
  std::vector<std::unique_ptr<Child>> procs;
  const pid_t pid = [&] {
    // The coordinator's pid: the newest matscan-coordinator child of ours.
    FILE* p =
        ::popen(("pgrep -n -P " + std::to_string(::getpid()) + " matscan-coordin").c_str(), "r");
    int v = 0;
    if (p && std::fscanf(p, "%d", &v) != 1) v = 0;
    if (p) ::pclose(p);
    return static_cast<pid_t>(v);
  }();
  const double cpu0 = CpuSeconds(pid);
  const auto start = Clock::now();
  for (int w = 0; w < workers; ++w) {
    ChildIo io;
    io.stdout_path = io.stderr_path = dir.path() + "/worker" + std::to_string(w) + ".log";
    procs.push_back(std::make_unique<Child>(
        std::vector<std::string>{MATSCAN_WORKER_PATH, "--coordinator", coordinator.endpoint(),
                                 "--slots", "1", "--prefetch", std::to_string(g_prefetch),
                                 "--cache-dir", dir.path() + "/cache" + std::to_string(w)},
        io));
  }
  while (Done(client) < static_cast<uint64_t>(n))
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  Run r;
  r.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  {
    Envelope e;
    const uint64_t id = g_request++;
    e.mutable_status()->set_request_id(id);
    std::optional<Envelope> s = client.Request(e, id);
    for (const Counter& c : s->status_reply().counters()) {
      if (c.name() == "turns") r.turns = c.value();
    }
  }
  r.coordinator_cpu = CpuSeconds(pid) - cpu0;
  procs.clear();
  coordinator.Terminate();
  return r;
}

double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// One STATUS round trip (counters and tasks by state), in ms.
double StatusMs(Peer& client) {
  const auto t0 = Clock::now();
  Done(client);
  return 1e3 * Seconds(t0);
}

std::string RandomBytes(size_t n) {
  std::mt19937_64 rng(42);
  std::string out(n, '\0');
  for (size_t i = 0; i + 8 <= n; i += 8) {
    const uint64_t v = rng();
    std::memcpy(&out[i], &v, 8);
  }
  return out;
}

// MB/s of storing `bytes` on a coordinator (BLOB_QUERY, chunks, verified,
// fsynced, recorded), as the rig agent and workers upload.
double UploadMBps(const std::string& bytes, size_t chunk) {
  TempDir dir;
  CoordinatorProcess coordinator(dir.path() + "/data", {});
  jobs::ClientConnection c(coordinator.endpoint(), std::chrono::seconds(10),
                           std::chrono::seconds(300));
  const std::string sha = Sha256Hex(bytes);
  const auto t0 = Clock::now();
  c.UploadBlob(
      sha, bytes.size(), [&](uint64_t o, uint64_t n) { return bytes.substr(o, n); }, chunk,
      "bench blob");
  const double s = Seconds(t0);
  coordinator.Terminate();
  return bytes.size() / 1e6 / s;
}

// The same chunks as envelopes through a bare ROUTER that parses each and
// replies a BLOB_STATE (stop and wait, as the upload): the transport's share.
double BareRouterMBps(const std::string& bytes, size_t chunk) {
  zmq::context_t context(1);
  zmq::socket_t router(context, zmq::socket_type::router);
  router.set(zmq::sockopt::linger, 0);
  router.bind("tcp://127.0.0.1:0");
  const std::string endpoint = router.get(zmq::sockopt::last_endpoint);
  std::atomic<bool> stop{false};
  std::thread server([&] {
    while (!stop.load()) {
      std::vector<zmq::message_t> frames;
      zmq::pollitem_t item{static_cast<void*>(router), 0, ZMQ_POLLIN, 0};
      zmq::poll(&item, 1, std::chrono::milliseconds(50));
      if (!(item.revents & ZMQ_POLLIN)) continue;
      for (bool more = true; more;) {
        zmq::message_t m;
        (void)router.recv(m);
        more = m.more();
        frames.push_back(std::move(m));
      }
      Envelope in, out;
      if (jobs::Decode(frames, 1, &in) != jobs::Refusal::kNone) continue;
      const UploadChunk& u = in.upload_chunk();
      out.mutable_blob_state()->set_request_id(u.request_id());
      out.mutable_blob_state()->set_received(u.offset() + u.data().size());
      const std::string body = out.SerializeAsString();
      router.send(zmq::buffer(frames[0].to_string()), zmq::send_flags::sndmore);
      router.send(zmq::buffer(jobs::kProtocol, std::strlen(jobs::kProtocol)),
                  zmq::send_flags::sndmore);
      router.send(zmq::buffer(body));
    }
  });
  double mbps = 0;
  {
    Peer p(endpoint);
    const auto t0 = Clock::now();
    for (uint64_t offset = 0, id = 1; offset < bytes.size(); offset += chunk, ++id) {
      Envelope e;
      UploadChunk* u = e.mutable_upload_chunk();
      u->set_request_id(id);
      u->set_sha256(std::string(64, 'a'));
      u->set_size(bytes.size());
      u->set_offset(offset);
      u->set_data(bytes.substr(offset, chunk));
      if (!p.Request(e, id)) throw std::runtime_error("bare router: no reply");
    }
    mbps = bytes.size() / 1e6 / Seconds(t0);
  }
  stop = true;
  server.join();
  return mbps;
}

// The bytes written to a file in chunks, then one fsync (what the store's
// disk costs at least).
double FileWriteMBps(const std::string& bytes, size_t chunk) {
  TempDir dir;
  const std::string path = dir.path() + "/blob";
  const auto t0 = Clock::now();
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  for (uint64_t offset = 0; offset < bytes.size(); offset += chunk) {
    const size_t n = std::min<size_t>(chunk, bytes.size() - offset);
    if (::write(fd, bytes.data() + offset, n) != static_cast<ssize_t>(n))
      throw std::runtime_error(path + ": write failed");
  }
  ::fsync(fd);
  ::close(fd);
  return bytes.size() / 1e6 / Seconds(t0);
}

void UploadRows(int megabytes) {
  const std::string bytes = RandomBytes(static_cast<size_t>(megabytes) << 20);
  for (const size_t chunk : {size_t{1} << 20, size_t{64} << 10}) {
    const double ours = UploadMBps(bytes, chunk);
    const double bare = BareRouterMBps(bytes, chunk);
    const double file = FileWriteMBps(bytes, chunk);
    std::printf(
        "upload %d MB in %zu KiB chunks: %6.1f MB/s (bare DEALER/ROUTER, no storage: %6.1f MB/s; "
        "write + fsync to a file: %6.1f MB/s)\n",
        megabytes, chunk >> 10, ours, bare, file);
  }
}

}  // namespace

int main(int argc, char** argv) {
  int tasks = 20000, rows = 1000000, peer_tasks = 5000, upload_mb = 64;
  for (int i = 1; i < argc; ++i) {
    if (std::string(argv[i]) == "--only-upload") tasks = rows = peer_tasks = 0;
  }
  for (int i = 1; i + 1 < argc; i += 2) {
    if (std::string(argv[i]) == "--upload-mb") upload_mb = std::atoi(argv[i + 1]);
    if (std::string(argv[i]) == "--tasks") tasks = std::atoi(argv[i + 1]);
    if (std::string(argv[i]) == "--rows") rows = std::atoi(argv[i + 1]);
    if (std::string(argv[i]) == "--prefetch") g_prefetch = std::atoi(argv[i + 1]);
    if (std::string(argv[i]) == "--peer-tasks") peer_tasks = std::atoi(argv[i + 1]);
  }
  if (upload_mb > 0) UploadRows(upload_mb);
  Run one, two;
  if (tasks > 0) {
    std::printf(
        "no-op tasks through matscan-coordinator + matscan-worker processes (1 slot, prefetch %d "
        "each),\n"
        "loopback, every transition committed (synchronous=FULL, one commit per poll turn)\n",
        g_prefetch);
    one = Throughput(1, tasks, "");
    std::printf(
        "1 worker : %6d tasks in %6.2f s = %7.0f tasks/s; coordinator CPU %.3f ms/task; %.1f "
        "tasks/turn\n",
        tasks, one.seconds, tasks / one.seconds, 1e3 * one.coordinator_cpu / tasks,
        static_cast<double>(tasks) / std::max<uint64_t>(one.turns, 1));
    two = Throughput(2, tasks, "");
    std::printf(
        "2 workers: %6d tasks in %6.2f s = %7.0f tasks/s; coordinator CPU %.3f ms/task; 2 vs 1: "
        "%.2fx\n",
        tasks, two.seconds, tasks / two.seconds, 1e3 * two.coordinator_cpu / tasks,
        one.seconds / two.seconds);
    const double per_task = 1e3 * two.coordinator_cpu / tasks;
    matscan::bench::Goal("jobs", "coordinator CPU per no-op task (2 workers)", matscan::bench::Fmt("%.3f ms", per_task),
                         "-", "-", "<= 0.2 ms", per_task <= 0.2);
  }

  // The peers, in the same run (tests/bench/jobs/peers.py, Debian's packages).
  if (peer_tasks > 0 && tasks > 0) {
    const std::string cmd = std::string("/usr/bin/python3 ") + MATSCAN_PEERS_SCRIPT + " --tasks " +
                            std::to_string(peer_tasks) + " 2>/dev/null";
    FILE* p = ::popen(cmd.c_str(), "r");
    char line[512];
    const double ours = tasks / two.seconds;
    while (p && std::fgets(line, sizeof line, p)) {
      std::string l(line);
      std::fputs(l.c_str(), stdout);
      const size_t eq = l.rfind("= ");
      if (eq != std::string::npos && l.find("tasks/s") != std::string::npos) {
        const double rate = std::atof(l.c_str() + eq + 2);
        if (rate > 0) {
          const std::string peer = l.substr(0, l.find(' '));
          std::printf("  matscan (2 workers, every transition durable) vs %s: %.1fx\n", peer.c_str(), ours / rate);
          const bool celery = peer.find("elery") != std::string::npos;
          matscan::bench::Goal("jobs", "no-op tasks/s, 2 workers, every transition durable",
                               matscan::bench::Fmt("%.0f", ours), peer + " " + matscan::bench::Fmt("%.0f", rate),
                               matscan::bench::Fmt("%.1fx", ours / rate), celery ? ">= 5x" : "-",
                               !celery || ours / rate >= 5);
        }
      }
    }
    if (p) ::pclose(p);
  }

  // A dead worker (silent from one moment: SIGKILL looks the same) with the
  // default heartbeat (1 s) and liveness (3): its task's re-issue delay.
  if (tasks > 0) {
    TempDir dir;
    CoordinatorProcess coordinator(dir.path() + "/data", {});
    Peer client(coordinator.endpoint());
    SubmitNoops(client, 1);
    Peer dead(coordinator.endpoint()), alive(coordinator.endpoint());
    Envelope ready;
    ready.mutable_ready()->set_incarnation(1);
    ready.mutable_ready()->set_slots(1);
    ready.mutable_ready()->set_worker_id("dead");
    dead.Send(ready);
    dead.ReceiveUntil([](const Envelope& e) { return e.has_assign(); });
    const auto died = Clock::now();  // its last message was before this
    ready.mutable_ready()->set_worker_id("alive");
    alive.Send(ready);
    Envelope heartbeat;
    heartbeat.mutable_heartbeat();
    double reissued = -1;
    while (reissued < 0 && Clock::now() - died < std::chrono::seconds(30)) {
      std::optional<Envelope> e = alive.Receive(std::chrono::milliseconds(100));
      if (e && e->has_assign())
        reissued = std::chrono::duration<double>(Clock::now() - died).count();
      alive.Send(heartbeat);
    }
    std::printf(
        "a dead worker's task re-issued %.2f s after its last message (heartbeat 1 s, liveness "
        "3)\n",
        reissued);
    matscan::bench::Goal("jobs", "a dead worker's task re-issued after", matscan::bench::Fmt("%.2f s", reissued), "-",
                         "-", "<= 5 s", reissued >= 0 && reissued <= 5);
    coordinator.Terminate();
  }

  // A restart with `rows` task rows: from the spawn to the first ASSIGN.
  if (rows > 0) {
    TempDir dir;
    std::string endpoint;
    {
      CoordinatorProcess coordinator(dir.path() + "/data", {});
      endpoint = coordinator.endpoint();
      Peer client(endpoint);
      const auto t0 = Clock::now();
      SubmitNoops(client, rows);
      std::printf("%d task rows inserted in %.2f s\n", rows,
                  std::chrono::duration<double>(Clock::now() - t0).count());
      double best = 1e9;
      for (int i = 0; i < 5; ++i) best = std::min(best, StatusMs(client));
      std::printf("STATUS with %d task rows: %.2f ms (best of 5)\n", rows, best);
      coordinator.Kill();
    }
    const auto t0 = Clock::now();
    CoordinatorProcess coordinator(dir.path() + "/data", {}, endpoint);
    Peer w(endpoint);
    Envelope ready;
    ready.mutable_ready()->set_worker_id("bench");
    ready.mutable_ready()->set_incarnation(1);
    ready.mutable_ready()->set_slots(1);
    w.Send(ready);
    std::optional<Envelope> a = w.ReceiveUntil([](const Envelope& e) { return e.has_assign(); });
    const double resumed = std::chrono::duration<double>(Clock::now() - t0).count();
    std::printf("restart with %d task rows (after SIGKILL): first ASSIGN %.3f s after the spawn%s\n", rows, resumed,
                a ? "" : " (NONE)");
    matscan::bench::Goal("jobs", "restart with " + std::to_string(rows) + " task rows: first ASSIGN",
                         matscan::bench::Fmt("%.3f s", resumed), "-", "-", "<= 5 s", a && resumed <= 5);
    coordinator.Terminate();
  }
  return 0;
}
