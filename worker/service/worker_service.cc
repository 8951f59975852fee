#include "worker/service/worker_service.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <random>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "coordinator/client_connection.h"
#include "coordinator/wire.h"
#include "storage/blob_store.h"
#include "storage/checksum.h"
#include "worker/service/blob_cache.h"
#include "worker/tasks/tasks.h"

namespace matscan::service {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// One task thread's blobs: its connection (kept across tasks) and the pins of
// the task it runs (released by EndTask, so its files stay until it ends).
class Access final : public tasks::BlobAccess {
 public:
  Access(BlobCache& cache, const std::string& endpoint, const jobs::CurveKeys& curve)
      : pins_(cache), endpoint_(endpoint), curve_(curve) {}
  std::string Path(const std::string& sha) override {
    return pins_.Path(sha, [this](const std::string& s, uint64_t offset, uint64_t* size) {
      return Conn().Fetch(s, offset, static_cast<uint32_t>(jobs::kMaxChunkBytes), size);
    });
  }
  std::string Put(const std::string& bytes) override {
    const std::string sha = Sha256Hex(bytes);
    Conn().UploadBlob(
        sha, bytes.size(),
        [&](uint64_t offset, uint64_t length) { return bytes.substr(offset, length); },
        jobs::kMaxChunkBytes, "output blob " + sha);
    return sha;
  }
  void EndTask() { pins_.Release(); }

 private:
  // Opened on first use: a task that needs no blob (noop) costs no connection.
  jobs::ClientConnection& Conn() {
    if (!conn_)
      conn_ = std::make_unique<jobs::ClientConnection>(endpoint_, std::chrono::seconds(5),
                                                       std::chrono::seconds(60), curve_);
    return *conn_;
  }
  BlobCache::Pins pins_;
  std::string endpoint_;
  jobs::CurveKeys curve_;
  std::unique_ptr<jobs::ClientConnection> conn_;
};

struct Finished {
  uint64_t task = 0;
  uint32_t attempt = 0;
  tasks::TaskOutcome outcome;
};

struct Work {
  uint64_t task = 0;
  uint32_t attempt = 0;
  std::string kind, input;
};

struct Running {
  uint32_t attempt = 0;
  uint32_t lease_ms = 0;
  Clock::time_point started, last_renewal;
};

std::string DefaultId() {
  char host[256] = "";
  ::gethostname(host, sizeof host - 1);
  return std::string(host) + ":" + std::to_string(::getpid());
}

}  // namespace

std::string WorkerOptions::Check() const {
  if (endpoint.empty()) return "endpoint is empty";
  if (slots < 1 || slots > 1024) return "slots must be in 1..1024";
  if (prefetch < 0 || slots + prefetch > 1024) return "prefetch must be in 0..1024 - slots";
  if (cache_bytes < (1u << 20)) return "cache must be at least 1 MB";
  if (heartbeat_ms < 10) return "heartbeat_ms must be >= 10";
  if (liveness < 1) return "liveness must be >= 1";
  if (reconnect_min_ms < 1 || reconnect_max_ms < reconnect_min_ms)
    return "reconnect_min_ms must be in 1..reconnect_max_ms";
  if (time_limit_s < 1) return "time_limit_s must be >= 1";
  return "";
}

WorkerStats RunWorker(const WorkerOptions& given, const std::atomic<bool>& stop) {
  WorkerOptions options = given;
  if (const std::string e = options.Check(); !e.empty())
    throw std::invalid_argument("worker options: " + e);
  if (options.worker_id.empty()) options.worker_id = DefaultId();
  if (options.cache_dir.empty())
    options.cache_dir = "/tmp/matscan-worker-" + std::to_string(::getpid());
  // What task threads share with this loop; kept alive by them, so a thread
  // still running after its task was handed back never touches freed state.
  struct Shared {
    Shared(const WorkerOptions& o) : options(o), cache(o.cache_dir, o.cache_bytes) {}
    ~Shared() {  // the last holder (the loop or a task thread still finishing) closes the pipe
      for (int fd : wake) {
        if (fd >= 0) ::close(fd);
      }
    }
    WorkerOptions options;
    BlobCache cache;
    std::mutex mu;
    std::deque<Finished> finished;  // guarded by mu
    std::deque<Work> work;          // guarded by mu: assigned, not yet on a thread
    std::condition_variable more_work;
    int wake[2] = {-1, -1};  // a task thread's byte wakes the loop's poll
  };
  const auto shared = std::make_shared<Shared>(options);
  {  // scratch directories of an earlier run's tasks (their links hold disk space)
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(options.cache_dir, ec)) {
      if (e.path().filename().string().rfind("scratch-", 0) == 0) fs::remove_all(e.path(), ec);
    }
  }
  if (::pipe2(shared->wake, O_CLOEXEC | O_NONBLOCK) != 0) throw std::runtime_error("pipe failed");
  std::random_device seed;
  std::mt19937_64 rng((static_cast<uint64_t>(seed()) << 32) ^ seed() ^
                      static_cast<uint64_t>(Clock::now().time_since_epoch().count()));
  uint64_t incarnation = 0;
  while (incarnation == 0) incarnation = rng();
  char host[256] = "";
  ::gethostname(host, sizeof host - 1);

  WorkerStats stats;
  std::map<uint64_t, Running> running;  // assigned to us: on a thread or queued
  std::vector<Finished> unsent;         // results waiting for a session
  zmq::context_t context(1);
  const auto heartbeat = std::chrono::milliseconds(options.heartbeat_ms);
  const auto liveness = heartbeat * options.liveness;
  int backoff_ms = options.reconnect_min_ms;

  // Never blocks: a DEALER whose handshake was refused (CURVE) has no pipe,
  // and a blocking send would wait for ever. False ends the session.
  auto send = [&](zmq::socket_t& s, const Envelope& e, Clock::time_point* last_send) {
    if (!jobs::Send(s, e, /*dontwait=*/true)) return false;
    *last_send = Clock::now();
    return true;
  };

  // One thread per slot, each with its own connection for blobs; they take
  // assigned tasks in order (what is beyond the slots waits: the prefetch).
  for (int t = 0; t < options.slots; ++t) {
    std::thread([shared, t] {
      Access access(shared->cache, shared->options.endpoint, shared->options.curve);
      for (uint64_t n = 0;; ++n) {
        Work w;
        {
          std::unique_lock<std::mutex> lock(shared->mu);
          shared->more_work.wait(lock, [&] { return !shared->work.empty(); });
          w = std::move(shared->work.front());
          shared->work.pop_front();
        }
        const std::string scratch =
            shared->cache.dir() + "/scratch-" + std::to_string(t) + "-" + std::to_string(n);
        Finished f{w.task, w.attempt, {}};
        try {
          f.outcome = tasks::RunTask(w.kind, w.input, access, scratch);
        } catch (const std::exception& ex) {
          f.outcome.ok = false;
          f.outcome.error = ex.what();
        }
        std::error_code ec;
        if (fs::exists(scratch, ec)) fs::remove_all(scratch, ec);
        access.EndTask();  // its links and paths are gone: the cache may evict its blobs
        std::lock_guard<std::mutex> lock(shared->mu);
        shared->finished.push_back(std::move(f));
        const char byte = 1;
        (void)!::write(shared->wake[1], &byte, 1);
      }
    }).detach();
  }

  while (!stop.load()) {
    jobs::MonitoredDealer dealer(context, options.endpoint, options.curve);
    zmq::socket_t& socket = dealer.socket;
    ++stats.sessions;
    Clock::time_point last_recv = Clock::now(), last_send = Clock::now();
    {
      Envelope ready;
      Ready* r = ready.mutable_ready();
      r->set_worker_id(options.worker_id);
      r->set_incarnation(incarnation);
      r->set_slots(static_cast<uint32_t>(options.slots + options.prefetch));
      r->set_host(host);
      for (const std::string& k : tasks::Kinds()) r->add_kinds(k);
      for (const auto& [task, run] : running) {
        TaskRef* ref = r->add_running();
        ref->set_task_id(task);
        ref->set_attempt(run.attempt);
      }
      send(socket, ready, &last_send);
    }
    bool heard = false;
    bool session = true;
    while (session) {
      if (stop.load()) {
        Envelope bye;
        bye.mutable_disconnect()->set_reason(
            running.empty() ? "worker stopping" : "worker stopping: handing its tasks back");
        send(socket, bye, &last_send);
        // linger 0 would drop it: give the DISCONNECT a moment to leave.
        socket.set(zmq::sockopt::linger, 500);
        stats.bytes_fetched = shared->cache.bytes_fetched();
        return stats;
      }
      zmq::pollitem_t items[2] = {{static_cast<void*>(socket), 0, ZMQ_POLLIN, 0},
                                  {nullptr, shared->wake[0], ZMQ_POLLIN, 0}};
      try {
        zmq::poll(items, 2, std::chrono::milliseconds(50));
      } catch (const zmq::error_t& e) {
        if (e.num() != EINTR) throw;
      }
      if (items[1].revents & ZMQ_POLLIN) {
        char drain[256];
        while (::read(shared->wake[0], drain, sizeof drain) > 0) {
        }
      }
      while (session) {
        Envelope e;
        jobs::Refusal refusal;
        if (!jobs::Receive(socket, std::chrono::milliseconds(0), &e, &refusal)) break;
        last_recv = Clock::now();
        heard = true;
        if (refusal != jobs::Refusal::kNone) continue;
        if (e.has_disconnect()) {
          std::fprintf(stderr, "matscan-worker: the coordinator ended the session (%s)\n",
                       e.disconnect().reason().c_str());
          session = false;
        } else if (e.has_assign()) {
          const Assign& a = e.assign();
          if (auto it = running.find(a.task_id()); it != running.end()) {
            // Ours already (its lease was lost and it came back to us): the
            // run in progress answers for the new attempt.
            it->second.attempt = a.attempt();
            it->second.lease_ms = a.lease_ms();
            continue;
          }
          if (static_cast<int>(running.size()) >= options.slots + options.prefetch) {
            Finished f{a.task_id(), a.attempt(), {}};
            f.outcome.error = "worker had no free slot (credit violated)";
            unsent.push_back(std::move(f));
            continue;
          }
          Running& run = running[a.task_id()];
          run.attempt = a.attempt();
          run.lease_ms = a.lease_ms();
          run.started = run.last_renewal = Clock::now();
          {
            std::lock_guard<std::mutex> lock(shared->mu);
            shared->work.push_back({a.task_id(), a.attempt(), a.kind(), a.input()});
          }
          shared->more_work.notify_one();
        }
      }
      if (heard) backoff_ms = options.reconnect_min_ms;
      {
        std::lock_guard<std::mutex> lock(shared->mu);
        while (!shared->finished.empty()) {
          unsent.push_back(std::move(shared->finished.front()));
          shared->finished.pop_front();
        }
      }
      size_t results_sent = 0;
      for (Finished& f : unsent) {
        auto it = running.find(f.task);
        if (it != running.end()) f.attempt = it->second.attempt;  // the latest attempt assigned
        Envelope r;
        Result* result = r.mutable_result();
        result->set_task_id(f.task);
        result->set_attempt(f.attempt);
        result->set_ok(f.outcome.ok);
        result->set_output(f.outcome.output);
        result->set_error(f.outcome.error);
        result->set_retryable(f.outcome.retryable);
        // Unsent, it stays running here: the next session's READY keeps its lease.
        if (!send(socket, r, &last_send)) {
          session = false;
          break;
        }
        if (it != running.end()) running.erase(it);
        ++results_sent;
        ++stats.tasks_run;
        if (!f.outcome.ok) ++stats.tasks_failed;
      }
      unsent.erase(unsent.begin(), unsent.begin() + static_cast<std::ptrdiff_t>(results_sent));
      const auto now = Clock::now();
      for (auto& [task, run] : running) {
        const auto renew_every = std::chrono::milliseconds(std::max<uint32_t>(run.lease_ms / 3, 1));
        if (now - run.last_renewal >= renew_every &&
            now - run.started < std::chrono::seconds(options.time_limit_s)) {
          Envelope p;
          p.mutable_progress()->set_task_id(task);
          p.mutable_progress()->set_attempt(run.attempt);
          if (!send(socket, p, &last_send)) session = false;
          run.last_renewal = now;
        }
      }
      if (now - last_send >= heartbeat) {
        Envelope h;
        h.mutable_heartbeat();
        if (!send(socket, h, &last_send)) session = false;
      }
      if (const std::string why = dealer.HandshakeFailure(); !why.empty()) {
        std::fprintf(stderr, "matscan-worker: %s: %s; reconnecting\n", options.endpoint.c_str(),
                     why.c_str());
        session = false;
      } else if (session && now - last_recv > liveness) {
        std::fprintf(stderr, "matscan-worker: no message from %s for %lld ms; reconnecting\n",
                     options.endpoint.c_str(), static_cast<long long>(liveness.count()));
        session = false;
      }
    }
    // Backoff with jitter before the next session (MDP: a new socket each time).
    const int jittered =
        backoff_ms / 2 + static_cast<int>(rng() % static_cast<uint64_t>(backoff_ms / 2 + 1));
    const auto until = Clock::now() + std::chrono::milliseconds(jittered);
    while (!stop.load() && Clock::now() < until)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    backoff_ms = std::min(backoff_ms * 2, options.reconnect_max_ms);
  }
  stats.bytes_fetched = shared->cache.bytes_fetched();
  return stats;
}

}  // namespace matscan::service
