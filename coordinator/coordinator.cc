#include "coordinator/coordinator.h"

#include <sys/stat.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <set>
#include <unordered_map>
#include <vector>
#include <zmq.hpp>

#include "capture.pb.h"
#include "coordinator/blob_requests.h"
#include "coordinator/dashboard_proto.h"
#include "coordinator/curve.h"
#include "coordinator/planner.h"
#include "coordinator/wire.h"
#include "coordinator/zap_handler.h"
#include "jobs.pb.h"
#include "proto/message_io.h"
#include "storage/blob_store.h"
#include "storage/checksum.h"
#include "storage/job_store.h"

namespace matscan::coordinator {
namespace {

using Clock = std::chrono::steady_clock;
using jobs::Refusal;

int64_t WallMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// tcp://HOST:PORT with a loopback HOST, or ipc://.
bool IsLocalEndpoint(const std::string& endpoint) {
  if (endpoint.rfind("ipc://", 0) == 0) return true;
  if (endpoint.rfind("tcp://", 0) != 0) return false;
  const std::string rest = endpoint.substr(6);
  const size_t colon = rest.rfind(':');
  if (colon == std::string::npos) return false;
  std::string host = rest.substr(0, colon);
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']')
    host = host.substr(1, host.size() - 2);
  return host == "localhost" || host == "::1" || host.rfind("127.", 0) == 0;
}

// A capture file name: one path component, no "..", no separators.
bool IsPlainFileName(const std::string& name) {
  return !name.empty() && name != "." && name != ".." && name.find('/') == std::string::npos &&
         name.find('\\') == std::string::npos && name.find('\0') == std::string::npos &&
         name.size() <= 255;
}

struct Worker {
  std::string worker_id;
  uint64_t incarnation = 0;
  std::string owner;  // worker_id/incarnation: the lease owner in the database
  int slots = 0;
  std::string host;
  std::vector<std::string> kinds;
  // Tasks occupying a slot (task id -> attempt): assigned here or reported
  // running in READY. A slot is freed only by that task's RESULT.
  std::map<int64_t, int> in_flight;
  Clock::time_point last_recv, last_send;
  // Its last message on the wall clock, and whether workers.last_seen has
  // it yet (persisted every kLastSeenEveryMs, not per message).
  int64_t last_recv_ms = 0;
  bool last_seen_stored = true;
  int Credit() const { return slots - static_cast<int>(in_flight.size()); }
};

// How often workers.last_seen is brought up to date (one statement per
// worker heard since, inside that turn's group commit).
constexpr int64_t kLastSeenEveryMs = 2000;

// SQLite rolled the whole turn back (SQLITE_FULL can do that): Turn starts over.
struct TurnLost : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct Outgoing {
  std::string peer;
  Envelope envelope;
};

}  // namespace

std::string CoordinatorOptions::Check() const {
  if (data_dir.empty()) return "data_dir is empty";
  if (bind.empty()) return "bind is empty";
  if (heartbeat_ms < 10 || heartbeat_ms > 60000) return "heartbeat_ms must be in 10..60000";
  if (liveness < 1 || liveness > 100) return "liveness must be in 1..100";
  if (lease_ms < 10) return "lease_ms must be >= 10";
  if (max_attempts < 1) return "max_attempts must be >= 1";
  if (backoff_ms < 0 || max_backoff_ms < backoff_ms)
    return "backoff_ms must be in 0..max_backoff_ms";
  if (max_blob_bytes < 1) return "max_blob_bytes must be >= 1";
  if (max_messages_per_turn < 1) return "max_messages_per_turn must be >= 1";
  return "";
}

struct Coordinator::Impl {
  explicit Impl(const CoordinatorOptions& o)
      : options(o),
        policy{o.max_attempts, o.backoff_ms, o.max_backoff_ms},
        socket(context, zmq::socket_type::router) {}

  CoordinatorOptions options;
  storage::RetryPolicy policy;
  std::unique_ptr<storage::JobStore> store;
  std::unique_ptr<storage::BlobStore> blobs;
  std::unique_ptr<Planner> planner;
  zmq::context_t context{1};
  zmq::socket_t socket;
  std::unique_ptr<ZapHandler> zap;  // with CURVE keys
  std::string endpoint;

  std::unordered_map<std::string, Worker> workers;  // by routing id
  std::vector<Outgoing> outgoing;                   // sent after the turn's commit
  std::set<std::string> lost;                       // routing ids a send failed to
  std::map<std::string, uint64_t> counters;
  // Leases found at start-up: failed unless their worker returns in time.
  std::map<int64_t, storage::LeasedTask> recovering;
  // Attempts whose RESULT was refused for want of room (§7.4), by task: when
  // their lease runs out (or their worker is lost, or the turn starts over)
  // the task runs again without that attempt counting - at once the first
  // time, then after a backoff that doubles with the task's refusals
  // (refusals_of_task) - so that a result
  // that never finds room is retried ever more slowly, not in a loop.
  // An attempt's refusal is forgotten once it has failed; the task's count
  // once its result is taken.
  std::map<int64_t, int> refused_results;
  std::map<int64_t, int> refusals_of_task;
  Clock::time_point recovery_deadline;
  bool maybe_runnable = true;
  Clock::time_point next_runnable_check, next_lease_check, next_last_seen;
  // Blobs stored but not yet durable nor recorded (MakeBlobsDurable).
  std::map<std::string, uint64_t> unrecorded;
  Clock::time_point oldest_unrecorded;
  bool recorded_in_turn = false;
  Clock::time_point next_full_log;

  void Count(const std::string& name, uint64_t n = 1) { counters[name] += n; }

  std::chrono::milliseconds Liveness() const {
    return std::chrono::milliseconds(int64_t{options.heartbeat_ms} * options.liveness);
  }

  void Queue(const std::string& peer, Envelope e) { outgoing.push_back({peer, std::move(e)}); }

  void ReplyError(const std::string& peer, uint64_t request_id, Error::Code code,
                  const std::string& message) {
    Envelope e;
    Error* error = e.mutable_error();
    error->set_request_id(request_id);
    error->set_code(code);
    error->set_message(message);
    Queue(peer, std::move(e));
  }

  // --- Peers ---------------------------------------------------------------

  // Ends a worker's session: its leases are failed (retried elsewhere).
  void ForgetWorker(const std::string& peer, const std::string& why) {
    auto it = workers.find(peer);
    if (it == workers.end()) return;
    const int64_t now = WallMs();
    // The worker failed, not the task: no backoff before it runs elsewhere.
    storage::RetryPolicy at_once = policy;
    at_once.backoff_ms = 0;
    for (const auto& [task, attempt] : it->second.in_flight) {
      if (store->FailTask(task, attempt, "worker " + it->second.worker_id + " " + why, true, now,
                          FailurePolicy(task, attempt, at_once)) !=
          storage::AfterFailure::kStale) {
        Count("leases_lost");
      }
      ForgetRefusal(task, attempt);
    }
    maybe_runnable = true;
    store->WorkerGone(it->second.worker_id);
    workers.erase(it);
  }

  void Drop(const std::string& peer, const std::string& category, const std::string& reason) {
    Count("dropped_" + category);
    Envelope e;
    e.mutable_disconnect()->set_reason(reason);
    Queue(peer, std::move(e));
    ForgetWorker(peer, "dropped (" + reason + ")");
  }

  // --- Worker messages -------------------------------------------------------

  void OnReady(const std::string& peer, const Ready& r) {
    if (workers.count(peer)) return Drop(peer, "out_of_order", "READY twice on one connection");
    if (r.worker_id().empty() || r.worker_id().size() > 256) {
      return Drop(peer, "malformed", "READY: worker_id must be 1..256 characters");
    }
    if (r.incarnation() == 0) return Drop(peer, "malformed", "READY: incarnation must be > 0");
    if (r.slots() < 1 || r.slots() > 1024)
      return Drop(peer, "malformed", "READY: slots must be in 1..1024");
    // The same worker on an older connection (or an earlier incarnation): that
    // session is over. The same incarnation keeps what it says it still runs.
    for (auto it = workers.begin(); it != workers.end();) {
      if (it->second.worker_id == r.worker_id()) {
        if (it->second.incarnation == r.incarnation()) {
          for (const TaskRef& ref : r.running()) {
            auto f = it->second.in_flight.find(static_cast<int64_t>(ref.task_id()));
            if (f != it->second.in_flight.end() && f->second == static_cast<int>(ref.attempt())) {
              it->second.in_flight.erase(f);
            }
          }
        }
        const std::string old = (it++)->first;
        ForgetWorker(old, "reconnected");
      } else {
        ++it;
      }
    }
    Worker w;
    w.worker_id = r.worker_id();
    w.incarnation = r.incarnation();
    w.owner = r.worker_id() + "/" + std::to_string(r.incarnation());
    w.slots = static_cast<int>(r.slots());
    w.host = r.host();
    w.kinds.assign(r.kinds().begin(), r.kinds().end());
    w.last_recv = w.last_send = Clock::now();
    const int64_t now = WallMs();
    for (const TaskRef& ref : r.running()) {
      const int64_t task = static_cast<int64_t>(ref.task_id());
      const int attempt = static_cast<int>(ref.attempt());
      // It occupies a slot whether or not its lease is still ours to keep.
      w.in_flight[task] = attempt;
      if (store->RenewLease(task, attempt, w.owner, now + options.lease_ms)) {
        recovering.erase(task);
        Count("leases_adopted");
      }
    }
    store->WorkerSeen(w.worker_id, w.incarnation, w.host, w.slots);
    Count("workers_ready");
    maybe_runnable = true;  // new credit
    workers[peer] = std::move(w);
  }

  void OnProgress(Worker& w, const Progress& p) {
    auto it = w.in_flight.find(static_cast<int64_t>(p.task_id()));
    if (it == w.in_flight.end() || it->second != static_cast<int>(p.attempt()) ||
        !store->RenewLease(it->first, it->second, w.owner, WallMs() + options.lease_ms)) {
      Count("progress_stale");
    }
  }

  void RefusedForRoom(int64_t task, int attempt) {
    Count("results_refused");
    refused_results[task] = attempt;
    ++refusals_of_task[task];
  }

  // The policy that fails attempt `attempt` of `task`: `counted` (the
  // coordinator's, or at once) unless its result was refused for room -
  // then not counted: at once after the task's first refusal, after
  // policy.backoff_ms doubled per refusal since, up to policy.max_backoff_ms. The caller forgets the refusal
  // (ForgetRefusal) once the attempt has failed.
  storage::RetryPolicy FailurePolicy(int64_t task, int attempt, const storage::RetryPolicy& counted) {
    const auto refused = refused_results.find(task);
    if (refused == refused_results.end() || refused->second != attempt) return counted;
    storage::RetryPolicy uncounted = policy;
    uncounted.counted = false;
    // The first refusal: at once; then --backoff-ms, doubling.
    const int refusals = refusals_of_task[task];
    int64_t backoff = refusals <= 1 ? 0 : policy.backoff_ms;
    for (int i = 2; i < refusals && backoff < policy.max_backoff_ms; ++i) backoff *= 2;
    uncounted.backoff_ms = static_cast<int>(std::min<int64_t>(backoff, policy.max_backoff_ms));
    uncounted.max_backoff_ms = uncounted.backoff_ms;
    return uncounted;
  }
  void ForgetRefusal(int64_t task, int attempt) {
    const auto refused = refused_results.find(task);
    if (refused != refused_results.end() && refused->second == attempt) refused_results.erase(refused);
  }

  void OnResult(Worker& w, const Result& r) {
    auto it = w.in_flight.find(static_cast<int64_t>(r.task_id()));
    if (it == w.in_flight.end() || it->second != static_cast<int>(r.attempt())) {
      Count("results_stale");
      return;
    }
    const int64_t task = it->first;
    const int attempt = it->second;
    // Out of flight once the result is taken (or failed); one refused for
    // want of room stays in flight, and leased, until its lease runs out.
    if (r.ok()) {
      // The result and what it plans next commit together, or neither does.
      store->Savepoint();
      try {
        if (store->CompleteTask(task, attempt, r.output(), WallMs())) {
          Count("results_accepted");
          refused_results.erase(task);
          refusals_of_task.erase(task);
          const std::optional<storage::TaskInfo> info = store->Task(task);
          if (info && planner->After(info->object_id, task, info->kind, info->input, r.output()) > 0) {
            maybe_runnable = true;
          }
        } else {
          Count("results_stale");
        }
        store->ReleaseSavepoint();
        w.in_flight.erase(task);
      } catch (const storage::StorageFull&) {
        // Not the result's fault: nothing of it is stored, the attempt stays
        // leased and runs out (§6.4), and the task runs again once there is
        // room without that attempt counting (§7.4). HandleSafely refuses it.
        if (store->InTransaction()) store->RollbackToSavepoint();
        RefusedForRoom(task, attempt);
        throw;
      } catch (const storage::BlobStoreFull&) {
        // An output blob the planner stores (Planner::PutBlob) found no room:
        // the same as a full database.
        store->RollbackToSavepoint();
        RefusedForRoom(task, attempt);
        throw;
      } catch (const PlanError& e) {
        // The worker's output does not fit the graph: that attempt failed.
        store->RollbackToSavepoint();
        w.in_flight.erase(task);
        Count("results_bad_output");
        if (store->FailTask(task, attempt, std::string("bad output: ") + std::string(e.what()).substr(0, 1000), false,
                            WallMs(), policy) ==
            storage::AfterFailure::kDead) {
          Count("tasks_dead");
        }
      } catch (const std::exception& e) {
        // The coordinator could not take it (a blob it cannot read, a row the
        // database refuses): that attempt failed, retried like any failure,
        // with the reason kept. If the database itself is broken, FailTask
        // throws too: HandleSafely rolls this message back (its task stays
        // leased, recovered when the lease expires) and the coordinator
        // serves on; it stops only if the turn's commit fails.
        store->RollbackToSavepoint();
        w.in_flight.erase(task);
        Count("results_not_stored");
        const std::string why = std::string(e.what()).substr(0, 1000);
        std::fprintf(stderr, "matscan-coordinator: task %lld: %s\n", static_cast<long long>(task), why.c_str());
        switch (store->FailTask(task, attempt, "coordinator: " + why, true, WallMs(), policy)) {
          case storage::AfterFailure::kDead:
            Count("tasks_dead");
            break;
          case storage::AfterFailure::kRetry:
            maybe_runnable = true;
            break;
          case storage::AfterFailure::kStale:
            break;
        }
      }
      return;
    }
    w.in_flight.erase(task);
    const std::string error = r.error().empty() ? "failed (no message)" : r.error().substr(0, 1000);
    switch (store->FailTask(task, attempt, error, r.retryable(), WallMs(), policy)) {
      case storage::AfterFailure::kRetry:
        Count("results_failed");
        maybe_runnable = true;
        break;
      case storage::AfterFailure::kDead:
        Count("results_failed");
        Count("tasks_dead");
        break;
      case storage::AfterFailure::kStale:
        Count("results_stale");
        break;
    }
  }

  // --- Client messages ---------------------------------------------------------

  bool CheckBlobRequest(const std::string& peer, uint64_t request_id, const std::string& sha,
                        uint64_t size) {
    if (std::string e = jobs::CheckBlobRequest(request_id, sha, size, options.max_blob_bytes);
        !e.empty()) {
      ReplyError(peer, request_id, Error::BAD_REQUEST, e);
      return false;
    }
    return true;
  }

  // The size of a blob the coordinator holds: recorded, or arrived and
  // waiting for the next MakeBlobsDurable. A file in the store that neither
  // names (a crash came between its rename and its record, maybe before it
  // was durable) is checked against its name first, and then counts as arrived.
  std::optional<uint64_t> Held(const std::string& sha) {
    if (const auto recorded = store->BlobSize(sha)) return recorded;
    if (auto it = unrecorded.find(sha); it != unrecorded.end()) return it->second;
    const auto on_disk = blobs->StoredSize(sha);
    if (!on_disk || !blobs->VerifyOrRemove(sha)) return std::nullopt;
    blobs->MarkUnsynced(sha);
    Arrived(sha, *on_disk);
    return on_disk;
  }

  bool Stored(const std::string& sha, uint64_t size) { return Held(sha) == size; }

  // The planner's check of a blob an output names: held, and then durable
  // and recorded in the open transaction.
  bool MakeBlobDurable(const std::string& sha) {
    if (store->BlobSize(sha)) return true;
    if (!Held(sha)) return false;
    MakeBlobsDurable();
    return true;
  }

  // A blob verified and renamed into the store (Durability::kAtSync): stored
  // for the uploader, durable and recorded at the next MakeBlobsDurable.
  void Arrived(const std::string& sha, uint64_t size) {
    if (unrecorded.empty()) oldest_unrecorded = Clock::now();
    unrecorded.emplace(sha, size);
  }

  // Every arrived blob made durable (one syncfs for all) and recorded in the
  // open transaction. Called before anything that refers to blobs commits (a
  // capture's acknowledgement, a result) and at most a second after a blob
  // arrived, so a crash costs at most that second's uploads, resent then.
  // They stay in `unrecorded` until the turn's commit has them (a savepoint
  // rolled back may take a record with it: it is written again). When the
  // sync fails the store removes them (they are sent again) and so are they
  // from here; BlobError is thrown.
  void MakeBlobsDurable() {
    if (unrecorded.empty()) return;
    try {
      blobs->Sync();
    } catch (const storage::BlobError&) {
      Count("blob_syncs_failed");
      for (auto it = unrecorded.begin(); it != unrecorded.end();) {
        it = store->BlobSize(it->first) ? std::next(it) : unrecorded.erase(it);
      }
      throw;
    }
    for (const auto& [sha, size] : unrecorded) store->RecordBlob(sha, size);
    Count("blob_syncs");
    recorded_in_turn = true;
  }

  // After the turn's commit: the blobs it recorded leave `unrecorded`.
  void ForgetRecordedBlobs() {
    if (!recorded_in_turn) return;
    recorded_in_turn = false;
    for (auto it = unrecorded.begin(); it != unrecorded.end();) {
      it = store->BlobSize(it->first) ? unrecorded.erase(it) : std::next(it);
    }
  }

  void QueueBlobState(const std::string& peer, uint64_t request_id, const std::string& sha,
                      uint64_t received, bool stored) {
    Envelope e;
    BlobState* s = e.mutable_blob_state();
    s->set_request_id(request_id);
    s->set_sha256(sha);
    s->set_received(received);
    s->set_stored(stored);
    Queue(peer, std::move(e));
  }

  void ReplyBlobState(const std::string& peer, uint64_t request_id, const std::string& sha,
                      uint64_t size) {
    Envelope e;
    BlobState* s = e.mutable_blob_state();
    s->set_request_id(request_id);
    s->set_sha256(sha);
    if (Stored(sha, size)) {
      s->set_stored(true);
      s->set_received(size);
    } else if (size == 0) {  // no chunk can carry it: the empty blob is stored on the query
      if (sha != Sha256Hex("")) {
        return ReplyError(peer, request_id, Error::BAD_CHECKSUM,
                          "blob " + sha + ": not the SHA-256 of 0 bytes");
      }
      blobs->Put("");
      store->RecordBlob(sha, 0);
      s->set_stored(true);
    } else {
      uint64_t received = blobs->Received(sha);
      if (received > size) {  // a .part for another size: start again
        blobs->Discard(sha);
        received = 0;
      } else if (received == size && size > 0) {
        // Every byte arrived but the coordinator stopped before storing it.
        if (blobs->Finish(sha, size, storage::Durability::kAtSync)) {
          Arrived(sha, size);
          Count("blobs_stored");
          s->set_stored(true);
        } else {
          Count("blobs_bad_checksum");
          received = 0;
        }
      }
      s->set_received(received);
    }
    Queue(peer, std::move(e));
  }

  void OnBlobQuery(const std::string& peer, const BlobQuery& q) {
    if (!CheckBlobRequest(peer, q.request_id(), q.sha256(), q.size())) return;
    ReplyBlobState(peer, q.request_id(), q.sha256(), q.size());
  }

  // The common case, a chunk continuing an upload open in the blob store,
  // costs no query and one write: the store knows it is not stored yet and
  // where it ends.
  void OnChunk(const std::string& peer, const UploadChunk& c) {
    if (std::string e = jobs::CheckUploadChunk(c, options.max_blob_bytes); !e.empty())
      return ReplyError(peer, c.request_id(), Error::BAD_REQUEST, e);
    if (!blobs->Uploading(c.sha256()) && Stored(c.sha256(), c.size()))
      return ReplyBlobState(peer, c.request_id(), c.sha256(), c.size());
    if (!blobs->Append(c.sha256(), c.size(), c.offset(), c.data())) {
      Count("chunks_resync");
      return ReplyBlobState(peer, c.request_id(), c.sha256(), c.size());
    }
    Count("chunks_received");
    Count("bytes_received", c.data().size());
    const uint64_t received = c.offset() + c.data().size();
    if (received < c.size())
      return QueueBlobState(peer, c.request_id(), c.sha256(), received, false);
    if (!blobs->Finish(c.sha256(), c.size(), storage::Durability::kAtSync)) {
      Count("blobs_bad_checksum");
      return ReplyError(
          peer, c.request_id(), Error::BAD_CHECKSUM,
          "blob " + c.sha256() + ": the bytes received do not hash to it; send it again");
    }
    Arrived(c.sha256(), c.size());
    Count("blobs_stored");
    // "Stored" lets the uploader go on to its next file; what is acknowledged
    // (a capture, a result) is made durable first (MakeBlobsDurable).
    QueueBlobState(peer, c.request_id(), c.sha256(), c.size(), true);
  }

  void OnFetch(const std::string& peer, const BlobFetch& f) {
    if (!CheckBlobRequest(peer, f.request_id(), f.sha256(), 0)) return;
    if (f.length() < 1 || f.length() > jobs::kMaxChunkBytes) {
      return ReplyError(peer, f.request_id(), Error::BAD_REQUEST, "length must be in 1..1048576");
    }
    const std::optional<uint64_t> size = Held(f.sha256());
    if (!size) return ReplyError(peer, f.request_id(), Error::NOT_FOUND, "no blob " + f.sha256());
    if (f.offset() > *size)
      return ReplyError(peer, f.request_id(), Error::BAD_REQUEST, "offset beyond the blob");
    Envelope e;
    BlobData* d = e.mutable_blob_data();
    d->set_request_id(f.request_id());
    d->set_sha256(f.sha256());
    d->set_offset(f.offset());
    d->set_size(*size);
    d->set_data(blobs->ReadRange(f.sha256(), f.offset(), f.length()));
    Count("bytes_served", d->data().size());
    Queue(peer, std::move(e));
  }

  void OnSubmit(const std::string& peer, const Submit& s) {
    const uint64_t id = s.request_id();
    if (id == 0) return ReplyError(peer, id, Error::BAD_REQUEST, "request_id must be > 0");
    if (s.batch().empty() || s.batch().size() > 256) {
      return ReplyError(peer, id, Error::BAD_REQUEST, "batch must be 1..256 characters");
    }
    if (s.manifest().empty() || s.manifest().size() > (1u << 20)) {
      return ReplyError(peer, id, Error::BAD_REQUEST, "manifest must be 1 byte .. 1 MiB");
    }
    CaptureManifest manifest;
    try {
      FromText(s.manifest(), &manifest, "manifest");
    } catch (const MessageIoError& e) {
      return ReplyError(peer, id, Error::BAD_REQUEST, e.what());
    }
    if (manifest.state() != CaptureManifest::COMPLETE) {
      return ReplyError(peer, id, Error::BAD_REQUEST, "manifest: the capture is not COMPLETE");
    }
    const std::string object = s.object().empty() ? manifest.object() : s.object();
    if (object.empty())
      return ReplyError(peer, id, Error::BAD_REQUEST, "object: empty (and none in the manifest)");
    if (s.train_material().size() > 256 || s.train_family().size() > 256) {
      return ReplyError(peer, id, Error::BAD_REQUEST, "train_material, train_family: at most 256 characters");
    }
    if (s.train_material().empty() && !s.train_family().empty()) {
      return ReplyError(peer, id, Error::BAD_REQUEST, "train_family without train_material");
    }
    std::map<std::string, const CaptureFile*> files;
    for (const CaptureFile& f : s.files()) {
      if (!IsPlainFileName(f.name())) {
        return ReplyError(peer, id, Error::BAD_REQUEST,
                          "files: '" + f.name() + "' is not a plain file name");
      }
      if (!storage::IsSha256Hex(f.sha256())) {
        return ReplyError(peer, id, Error::BAD_REQUEST,
                          "files: " + f.name() + ": sha256 is not 64 hex digits");
      }
      if (!files.emplace(f.name(), &f).second) {
        return ReplyError(peer, id, Error::BAD_REQUEST, "files: " + f.name() + " appears twice");
      }
    }
    for (const CapturedFrame& frame : manifest.frames()) {
      auto it = files.find(frame.file());
      if (it == files.end()) {
        return ReplyError(peer, id, Error::BAD_REQUEST,
                          "files: the manifest's frame " + frame.file() + " is missing");
      }
      if (!frame.sha256().empty() && frame.sha256() != it->second->sha256()) {
        return ReplyError(peer, id, Error::BAD_REQUEST,
                          "files: " + frame.file() + ": sha256 differs from the manifest's");
      }
    }
    std::string missing;
    int num_missing = 0;
    for (const auto& [name, f] : files) {
      if (!Stored(f->sha256(), f->size())) {
        if (num_missing++ < 3) missing += (missing.empty() ? "" : ", ") + name;
      }
    }
    if (num_missing > 0) {
      return ReplyError(peer, id, Error::MISSING_BLOBS,
                        std::to_string(num_missing) + " file(s) not stored yet: " + missing +
                            (num_missing > 3 ? ", ..." : ""));
    }
    const std::string manifest_sha = blobs->Put(s.manifest(), storage::Durability::kAtSync);
    Arrived(manifest_sha, s.manifest().size());
    try {
      MakeBlobsDurable();  // every byte of the capture, before it is acknowledged
    } catch (const storage::BlobError& e) {
      // They were removed: the uploader sends them again (§8.1).
      return ReplyError(peer, id, Error::MISSING_BLOBS, std::string("the blob store lost them: ") + e.what());
    }
    storage::NewCapture capture;
    capture.batch = s.batch();
    capture.object = object;
    capture.manifest_sha256 = manifest_sha;
    capture.priority = s.priority();
    capture.train_material = s.train_material();
    capture.train_family = s.train_family();
    for (const auto& [name, f] : files) capture.files.push_back({name, f->sha256()});
    const storage::CaptureIds ids = store->AddCapture(capture);
    if (ids.duplicate) {
      // The same bytes as an earlier scan: only a resend of that same
      // submission is answered with its ids; another purpose is refused.
      const std::optional<storage::ObjectInfo> first = store->Object(ids.object_id);
      if (first && (first->train_material != s.train_material() || first->train_family != s.train_family())) {
        return ReplyError(peer, id, Error::BAD_REQUEST,
                          "this capture is already stored as object " + std::to_string(ids.object_id) + " (" +
                              (first->train_material.empty() ? std::string("a catalogue scan")
                                                             : "a training scan of " + first->train_material) +
                              "); scan the swatch again to submit it as " +
                              (s.train_material().empty() ? std::string("a catalogue scan")
                                                          : "a training scan of " + s.train_material()));
      }
    }
    uint32_t planned = 0;
    if (!ids.duplicate) {
      // The task graph's first stage; each next one is planned when the one
      // before it is DONE (Planner).
      google::protobuf::RepeatedPtrField<CaptureFile> listed;
      for (const auto& [name, f] : files) *listed.Add() = *f;
      planner->PlanCapture(ids.object_id, ids.capture_id, manifest_sha, listed, s.priority());
      planned = 1;
      maybe_runnable = true;
      Count("captures_acknowledged");
    } else {
      Count("captures_duplicate");
    }
    Envelope e;
    SubmitAck* ack = e.mutable_submit_ack();
    ack->set_request_id(id);
    ack->set_capture_id(static_cast<uint64_t>(ids.capture_id));
    ack->set_object_id(static_cast<uint64_t>(ids.object_id));
    ack->set_capture_sha256(manifest_sha);
    ack->set_duplicate(ids.duplicate);
    ack->set_tasks_planned(planned);
    Queue(peer, std::move(e));
  }

  void OnSubmitTasks(const std::string& peer, const SubmitTasks& s) {
    if (s.request_id() == 0)
      return ReplyError(peer, 0, Error::BAD_REQUEST, "request_id must be > 0");
    if (s.kind() != "noop")
      return ReplyError(peer, s.request_id(), Error::BAD_REQUEST, "kind must be noop");
    if (s.object().size() > 256 || s.batch().size() > 256 || s.object().empty() != s.batch().empty()) {
      return ReplyError(peer, s.request_id(), Error::BAD_REQUEST,
                        "object and batch: both or neither, 1..256 characters each");
    }
    const int64_t object_id = s.object().empty() ? 0 : store->AddObject(s.batch(), s.object(), s.priority());
    for (const std::string& input : s.inputs()) store->AddTask(object_id, s.kind(), input, s.priority());
    maybe_runnable = true;
    Envelope e;
    e.mutable_done()->set_request_id(s.request_id());
    e.mutable_done()->set_tasks_changed(static_cast<uint32_t>(s.inputs_size()));
    Queue(peer, std::move(e));
  }

  void OnStatus(const std::string& peer, const StatusRequest& s) {
    Envelope e;
    StatusReply* r = e.mutable_status_reply();
    r->set_request_id(s.request_id());
    for (const auto& [name, value] : counters) {
      Counter* c = r->add_counters();
      c->set_name(name);
      c->set_value(value);
    }
    for (const auto& [state, n] : store->CountTasksByState()) {
      Counter* c = r->add_tasks_by_state();
      c->set_name(state);
      c->set_value(static_cast<uint64_t>(n));
    }
    r->set_workers(static_cast<uint32_t>(workers.size()));
    if (s.dashboard()) {
      storage::DashboardOptions options;
      options.batch = s.batch();
      options.now_ms = WallMs();
      try {
        jobs::ToProto(store->ReadDashboard(options), r->mutable_dashboard());
      } catch (const storage::StorageError& e) {
        if (!s.batch().empty() && std::string(e.what()).rfind("no batch", 0) == 0) {
          return ReplyError(peer, s.request_id(), Error::NOT_FOUND, e.what());
        }
        throw;
      }
    }
    if (s.object_id() != 0) {
      const auto state = store->ObjectState(static_cast<int64_t>(s.object_id()));
      if (!state) {
        return ReplyError(peer, s.request_id(), Error::NOT_FOUND,
                          "no object " + std::to_string(s.object_id()));
      }
      r->set_object_id(s.object_id());
      r->set_object_state(*state);
      for (const storage::TaskInfo& t : store->ObjectTasks(static_cast<int64_t>(s.object_id()))) {
        TaskStatus* ts = r->add_tasks();
        ts->set_task_id(static_cast<uint64_t>(t.id));
        ts->set_kind(t.kind);
        ts->set_state(t.state);
        ts->set_attempt(static_cast<uint32_t>(t.attempt));
        ts->set_last_error(t.last_error);
      }
    }
    Queue(peer, std::move(e));
  }

  void ReplyDone(const std::string& peer, uint64_t request_id, int tasks, int objects) {
    Envelope e;
    e.mutable_done()->set_request_id(request_id);
    e.mutable_done()->set_tasks_changed(static_cast<uint32_t>(tasks));
    e.mutable_done()->set_objects_changed(static_cast<uint32_t>(objects));
    Queue(peer, std::move(e));
  }

  // §8.5: exactly one of object_id and batch.
  void OnCancel(const std::string& peer, const CancelRequest& c) {
    const uint64_t id = c.request_id();
    if (id == 0) return ReplyError(peer, 0, Error::BAD_REQUEST, "request_id must be > 0");
    if ((c.object_id() != 0) == !c.batch().empty())
      return ReplyError(peer, id, Error::BAD_REQUEST, "CANCEL: give exactly one of object_id and batch");
    if (c.batch().size() > 256) return ReplyError(peer, id, Error::BAD_REQUEST, "batch must be 1..256 characters");
    if (c.object_id() != 0) {
      if (store->ObjectState(static_cast<int64_t>(c.object_id())) == "DONE") {
        return ReplyError(peer, id, Error::WRONG_STATE,
                          "object " + std::to_string(c.object_id()) + " is DONE: its results are stored, nothing to cancel");
      }
      const std::optional<int> n = store->CancelObject(static_cast<int64_t>(c.object_id()));
      if (!n) return ReplyError(peer, id, Error::NOT_FOUND, "no object " + std::to_string(c.object_id()));
      return ReplyDone(peer, id, *n, 1);
    }
    const auto n = store->CancelBatch(c.batch());
    if (!n) return ReplyError(peer, id, Error::NOT_FOUND, "no batch '" + c.batch() + "'");
    ReplyDone(peer, id, n->tasks, n->objects);
  }

  // §8.5: exactly one of object_id, task_id and dead; batch only with dead.
  void OnRetry(const std::string& peer, const RetryRequest& r) {
    const uint64_t id = r.request_id();
    if (id == 0) return ReplyError(peer, 0, Error::BAD_REQUEST, "request_id must be > 0");
    if ((r.object_id() != 0) + (r.task_id() != 0) + r.dead() != 1)
      return ReplyError(peer, id, Error::BAD_REQUEST, "RETRY: give exactly one of object_id, task_id and dead");
    if (!r.batch().empty() && !r.dead())
      return ReplyError(peer, id, Error::BAD_REQUEST, "RETRY: batch goes only with dead");
    if (r.batch().size() > 256) return ReplyError(peer, id, Error::BAD_REQUEST, "batch must be 1..256 characters");
    if (r.object_id() != 0) {
      const std::optional<int> n = store->RetryObject(static_cast<int64_t>(r.object_id()));
      if (!n) return ReplyError(peer, id, Error::NOT_FOUND, "no object " + std::to_string(r.object_id()));
      maybe_runnable = true;
      return ReplyDone(peer, id, *n, *n > 0 ? 1 : 0);
    }
    if (r.task_id() != 0) {
      const std::string task = "task " + std::to_string(r.task_id());
      const std::optional<storage::JobStore::RetriedTask> retried = store->RetryTask(static_cast<int64_t>(r.task_id()));
      if (!retried) return ReplyError(peer, id, Error::NOT_FOUND, "no " + task);
      const std::string& was = retried->was;
      if (was == "DONE")
        return ReplyError(peer, id, Error::WRONG_STATE,
                          task + " is DONE: its result is stored, and a DONE task is never run again");
      if (was != "DEAD" && was != "CANCELLED")
        return ReplyError(peer, id, Error::WRONG_STATE,
                          task + " is " + was + ": only a DEAD or CANCELLED task can be retried");
      maybe_runnable = true;
      return ReplyDone(peer, id, 1, retried->object_id > 0 ? 1 : 0);
    }
    const auto n = store->RetryDeadTasks(r.batch());
    if (!n) return ReplyError(peer, id, Error::NOT_FOUND, "no batch '" + r.batch() + "'");
    maybe_runnable = true;
    ReplyDone(peer, id, n->tasks, n->objects);
  }

  // --- One message -------------------------------------------------------------

  void Handle(const std::string& peer, const Envelope& e) {
    auto wit = workers.find(peer);
    Worker* worker = wit == workers.end() ? nullptr : &wit->second;
    if (worker) {  // any message counts
      worker->last_recv = Clock::now();
      worker->last_recv_ms = WallMs();
      worker->last_seen_stored = false;
    }
    switch (e.body_case()) {
      case Envelope::kReady:
        return OnReady(peer, e.ready());
      case Envelope::kHeartbeat:
        if (!worker) return Drop(peer, "out_of_order", "HEARTBEAT before READY");
        return;
      case Envelope::kProgress:
        if (!worker) return Drop(peer, "out_of_order", "PROGRESS before READY");
        return OnProgress(*worker, e.progress());
      case Envelope::kResult:
        if (!worker) return Drop(peer, "out_of_order", "RESULT before READY");
        OnResult(*worker, e.result());
        return;
      case Envelope::kDisconnect:
        if (worker) {
          Count("workers_disconnected");
          ForgetWorker(peer, "disconnected");
        }
        return;
      case Envelope::kBlobQuery:
        return OnBlobQuery(peer, e.blob_query());
      case Envelope::kUploadChunk:
        return OnChunk(peer, e.upload_chunk());
      case Envelope::kBlobFetch:
        return OnFetch(peer, e.blob_fetch());
      case Envelope::kSubmit:
        return OnSubmit(peer, e.submit());
      case Envelope::kSubmitTasks:
        return OnSubmitTasks(peer, e.submit_tasks());
      case Envelope::kStatus:
        return OnStatus(peer, e.status());
      case Envelope::kCancel:
        return OnCancel(peer, e.cancel());
      case Envelope::kRetry:
        return OnRetry(peer, e.retry());
      default:
        // ASSIGN, BLOB_STATE, SUBMIT_ACK, ...: only the coordinator sends them.
        return Drop(peer, "unknown", "a message the coordinator does not take");
    }
  }

  uint64_t RequestIdOf(const Envelope& e) {
    switch (e.body_case()) {
      case Envelope::kBlobQuery:
        return e.blob_query().request_id();
      case Envelope::kUploadChunk:
        return e.upload_chunk().request_id();
      case Envelope::kSubmit:
        return e.submit().request_id();
      case Envelope::kBlobFetch:
        return e.blob_fetch().request_id();
      case Envelope::kSubmitTasks:
        return e.submit_tasks().request_id();
      case Envelope::kStatus:
        return e.status().request_id();
      case Envelope::kCancel:
        return e.cancel().request_id();
      case Envelope::kRetry:
        return e.retry().request_id();
      default:
        return 0;
    }
  }

  // The database or the blob store is full: logged at most once a second.
  void NoteFull(const std::string& what) {
    Count("storage_full");
    const auto now = Clock::now();
    if (now < next_full_log) return;
    next_full_log = now + std::chrono::seconds(1);
    std::fprintf(stderr, "matscan-coordinator: storage full, refusing what needs room: %s\n", what.c_str());
  }

  std::string FullMessage(const std::exception& e, bool database) const {
    if (database) {
      return options.data_dir + "/matscan.db is full" +
             (options.max_db_bytes ? " (--max-db-mb " + std::to_string(options.max_db_bytes >> 20) + ")" : "") +
             "; nothing was changed, send it again later: " + e.what();
    }
    return "the blob store " + options.data_dir + " is full; nothing was stored, send it again later: " + e.what();
  }

  // One message, its writes inside a savepoint: a failure undoes only them.
  void HandleSafely(const std::string& peer, const Envelope& e) {
    const size_t queued = outgoing.size();
    store->Savepoint();
    try {
      Handle(peer, e);
      store->ReleaseSavepoint();
    } catch (const storage::StorageFull& ex) {
      // SQLite undid the statement; if it undid the whole turn, Turn starts over.
      if (!store->InTransaction()) throw TurnLost(ex.what());
      store->RollbackToSavepoint();
      outgoing.resize(queued);
      NoteFull(ex.what());
      Count("storage_full_refused");
      if (const uint64_t id = RequestIdOf(e)) ReplyError(peer, id, Error::STORAGE_FULL, FullMessage(ex, true));
    } catch (const storage::BlobStoreFull& ex) {
      store->RollbackToSavepoint();
      outgoing.resize(queued);
      NoteFull(ex.what());
      Count("storage_full_refused");
      if (const uint64_t id = RequestIdOf(e)) ReplyError(peer, id, Error::STORAGE_FULL, FullMessage(ex, false));
    } catch (const std::exception& ex) {
      store->RollbackToSavepoint();
      outgoing.resize(queued);
      Count("internal_errors");
      std::fprintf(stderr, "matscan-coordinator: %s\n", ex.what());
      if (const uint64_t id = RequestIdOf(e)) ReplyError(peer, id, Error::INTERNAL, ex.what());
    }
  }

  // --- A full database -------------------------------------------------------------

  // `body` (writes of the coordinator's own: timers, dispatch) in a savepoint.
  // When the database is full it is undone and false returned: it is tried
  // again in a later turn. `body` changes memory only after its writes.
  template <typename F>
  bool Guarded(F&& body) {
    const size_t queued = outgoing.size();
    store->Savepoint();
    try {
      body();
      store->ReleaseSavepoint();
      return true;
    } catch (const storage::StorageFull& e) {
      if (!store->InTransaction()) throw TurnLost(e.what());
      store->RollbackToSavepoint();
      outgoing.resize(queued);
      NoteFull(e.what());
      return false;
    } catch (...) {
      if (store->InTransaction()) store->RollbackToSavepoint();
      outgoing.resize(queued);
      throw;
    }
  }

  // The turn's transaction is gone (SQLite rolled it back whole on
  // SQLITE_FULL, or its commit found no room): nothing of the turn happened,
  // and what memory says of it cannot be trusted. The coordinator starts over
  // as after a restart (§9.2): every worker is told DISCONNECT (it comes back
  // with READY and its running tasks), leases are recovered, blobs not yet
  // recorded are checked again when asked for; no reply of the turn is sent.
  void StartOver(const std::string& why) {
    store->Rollback();
    outgoing.clear();
    for (const auto& [peer, w] : workers) {
      Envelope e;
      e.mutable_disconnect()->set_reason("the coordinator's storage is full; connect again");
      Queue(peer, std::move(e));
    }
    workers.clear();
    lost.clear();
    unrecorded.clear();
    recorded_in_turn = false;
    recovering.clear();
    for (const storage::LeasedTask& t : store->LeasedTasks()) recovering[t.id] = t;
    recovery_deadline = Clock::now() + 2 * Liveness();
    maybe_runnable = true;
    Count("turns_lost");
    NoteFull(why);
  }

  // --- Timers and dispatch ---------------------------------------------------------

  void Timers() {
    const auto now = Clock::now();
    for (auto it = workers.begin(); it != workers.end();) {
      const std::string peer = (it++)->first;
      Worker& w = workers.at(peer);
      if (now - w.last_recv > Liveness()) {
        Guarded([&] {
          Envelope e;
          e.mutable_disconnect()->set_reason("no message for " + std::to_string(Liveness().count()) +
                                             " ms");
          Queue(peer, std::move(e));
          ForgetWorker(peer, "lost (no message for " + std::to_string(Liveness().count()) + " ms)");
          Count("workers_lost");
        });
      } else if (now - w.last_send >= std::chrono::milliseconds(options.heartbeat_ms)) {
        Envelope e;
        e.mutable_heartbeat();
        Queue(peer, std::move(e));
      }
    }
    for (auto it = lost.begin(); it != lost.end();) {
      const std::string peer = *it;
      if (workers.count(peer)) {
        if (!Guarded([&] { ForgetWorker(peer, "unreachable"); })) {
          ++it;  // again next turn
          continue;
        }
        Count("workers_unreachable");
      }
      it = lost.erase(it);
    }
    if (now >= next_last_seen) {
      next_last_seen = now + std::chrono::milliseconds(kLastSeenEveryMs);
      std::vector<std::pair<std::string, int64_t>> heard;
      for (auto& [peer, w] : workers) {
        if (w.last_seen_stored) continue;
        heard.emplace_back(w.worker_id, w.last_recv_ms);
        w.last_seen_stored = true;
      }
      if (!Guarded([&] { store->WorkersHeard(heard); })) {
        for (auto& [peer, w] : workers) w.last_seen_stored = false;
      }
    }
    if (!unrecorded.empty() && now - oldest_unrecorded >= std::chrono::seconds(1)) {
      try {
        Guarded([&] { MakeBlobsDurable(); });
      } catch (const storage::BlobError& e) {  // removed: their uploaders send them again
        std::fprintf(stderr, "matscan-coordinator: %s\n", e.what());
        oldest_unrecorded = now;
      }
    }
    const int64_t wall = WallMs();
    if (!recovering.empty() && now >= recovery_deadline) {
      storage::RetryPolicy at_once = policy;
      at_once.backoff_ms = 0;
      int failed = 0;
      if (Guarded([&] {
            failed = 0;
            for (const auto& [task, lease] : recovering) {
              if (store->FailTask(task, lease.attempt,
                                  "worker " + lease.owner + " did not return after a coordinator restart",
                                  true, wall, FailurePolicy(task, lease.attempt, at_once)) !=
                  storage::AfterFailure::kStale) {
                ++failed;
              }
            }
          })) {
        Count("leases_lost", failed);
        for (const auto& [task, lease] : recovering) ForgetRefusal(task, lease.attempt);
        recovering.clear();
        maybe_runnable = true;
      }
    }
    if (now >= next_lease_check) {
      next_lease_check = now + std::chrono::milliseconds(100);
      for (const storage::LeasedTask& t : store->ExpiredLeases(wall, 256)) {
        if (recovering.count(t.id)) continue;
        const storage::RetryPolicy failure = FailurePolicy(t.id, t.attempt, policy);
        const bool not_counted = !failure.counted;
        if (!Guarded([&] {
              store->FailTask(
                  t.id, t.attempt,
                  not_counted ? std::string("its result was refused for want of room (not counted)")
                              : "lease expired (no result within " +
                                    std::to_string(options.lease_ms) + " ms)",
                  true, wall, failure);
            })) {
          break;
        }
        ForgetRefusal(t.id, t.attempt);
        if (not_counted) {
          // Its worker sent its result (refused): that slot is free again.
          for (auto& [peer, w] : workers) {
            const auto f = w.in_flight.find(t.id);
            if (f != w.in_flight.end() && f->second == t.attempt) w.in_flight.erase(f);
          }
        }
        Count(not_counted ? "leases_refused_retried" : "leases_expired");
        maybe_runnable = true;
      }
    }
  }

  void Dispatch() {
    const auto now = Clock::now();
    if (!maybe_runnable && now < next_runnable_check) return;
    next_runnable_check = now + std::chrono::milliseconds(100);  // backoffs end without an event
    const int64_t wall = WallMs();
    // Round robin, one task per worker with credit per round, until the
    // credit or the runnable tasks run out.
    for (bool claimed_any = true; claimed_any;) {
      claimed_any = false;
      bool tried = false;
      for (auto& [peer, w] : workers) {
        if (w.Credit() <= 0) continue;
        tried = true;
        std::optional<storage::ClaimedTask> t;
        if (!Guarded([&] { t = store->ClaimTask(w.owner, wall, options.lease_ms, w.kinds); })) {
          return;  // no room for a lease: again in a later turn
        }
        if (!t) continue;
        claimed_any = true;
        w.in_flight[t->id] = t->attempt;
        Envelope e;
        Assign* a = e.mutable_assign();
        a->set_task_id(static_cast<uint64_t>(t->id));
        a->set_attempt(static_cast<uint32_t>(t->attempt));
        a->set_lease_ms(static_cast<uint32_t>(options.lease_ms));
        a->set_kind(t->kind);
        a->set_input(std::move(t->input));
        Queue(peer, std::move(e));
        Count("tasks_assigned");
      }
      // Workers with credit found nothing: wait for an event (or the recheck).
      if (tried && !claimed_any) maybe_runnable = false;
    }
  }

  void Flush() {
    for (Outgoing& o : outgoing) {
      const std::string body = o.envelope.SerializeAsString();
      bool sent = false;
      try {
        const auto flags = zmq::send_flags::dontwait;
        sent = socket.send(zmq::buffer(o.peer), flags | zmq::send_flags::sndmore).has_value() &&
               socket
                   .send(zmq::buffer(jobs::kProtocol, std::strlen(jobs::kProtocol)),
                         flags | zmq::send_flags::sndmore)
                   .has_value() &&
               socket.send(zmq::buffer(body), flags).has_value();
      } catch (const zmq::error_t&) {
        sent = false;  // EHOSTUNREACH: the peer is gone (ROUTER_MANDATORY)
      }
      auto it = workers.find(o.peer);
      if (!sent) {
        Count("sends_failed");
        if (it != workers.end()) lost.insert(o.peer);
      } else if (it != workers.end()) {
        it->second.last_send = Clock::now();
      }
    }
    outgoing.clear();
  }

  // The ZAP user id of a message is its sender's key (ZapHandler).
  bool FromAllowedKey(zmq::message_t& frame) {
    const char* key = zmq_msg_gets(frame.handle(), "User-Id");
    return key && zap->Allows(key);
  }

  void Turn() {
    Count("turns");
    if (zap) zap->Refresh();
    store->Begin();
    try {
      for (int i = 0; i < options.max_messages_per_turn; ++i) {
        std::vector<zmq::message_t> frames;
        if (!jobs::ReceiveFrames(socket, &frames)) break;
        Count("messages_received");
        const std::string peer = frames[0].to_string();
        if (zap && !FromAllowedKey(frames.back())) {
          // Revoked after its handshake: it gets nothing more, as an unknown key.
          Count("dropped_revoked");
          Guarded([&] { ForgetWorker(peer, "revoked"); });
          continue;
        }
        Envelope e;
        const Refusal refusal = jobs::Decode(frames, 1, &e);
        if (refusal != Refusal::kNone) {
          Guarded([&] {
            Drop(peer, jobs::RefusalName(refusal),
                 std::string("refused a ") + jobs::RefusalName(refusal) + " message");
          });
          continue;
        }
        HandleSafely(peer, e);
      }
      Timers();
      Dispatch();
      store->Commit();
      ForgetRecordedBlobs();
    } catch (const TurnLost& e) {
      StartOver(e.what());
    } catch (const storage::StorageFull& e) {
      // The commit found no room (a disk full under the WAL).
      StartOver(e.what());
    } catch (const std::exception& e) {
      store->Rollback();
      throw CoordinatorError(
          std::string("the database failed; stopping with nothing unacknowledged lost: ") +
          e.what());
    }
    Flush();
  }
};

Coordinator::Coordinator(const CoordinatorOptions& options)
    : impl_(std::make_unique<Impl>(options)) {
  if (const std::string e = options.Check(); !e.empty())
    throw CoordinatorError("coordinator options: " + e);
  const std::string key_file = jobs::CoordinatorKeyBase(options.data_dir) + ".key";
  struct stat st;
  const bool keys = ::stat(key_file.c_str(), &st) == 0;
  if (options.curve && !keys) {
    throw CoordinatorError(key_file + ": missing (--curve needs the coordinator's key: `matscan " +
                           "keys generate --data " + options.data_dir + "`)");
  }
  if (!keys && !options.allow_remote && !IsLocalEndpoint(options.bind)) {
    throw CoordinatorError("--bind " + options.bind +
                           ": only loopback (127.0.0.1, ::1, localhost) or ipc:// without CURVE "
                           "keys (create them with `matscan keys generate --data " +
                           options.data_dir + "`)");
  }
  Impl& m = *impl_;
  if (keys) {
    try {
      const std::string secret = jobs::ReadKeyFile(key_file);
      // The handler first: a CURVE socket whose context has none lets every key in.
      m.zap = std::make_unique<ZapHandler>(m.context, jobs::AllowListPath(options.data_dir));
      jobs::ApplyServer(m.socket, secret);
    } catch (const jobs::KeyError& e) {
      throw CoordinatorError(e.what());
    } catch (const zmq::error_t& e) {
      throw CoordinatorError(std::string("CURVE: ") + e.what());
    }
  }
  try {
    m.blobs = std::make_unique<storage::BlobStore>(options.data_dir);
    storage::JobStoreOptions store_options;
    store_options.max_bytes = options.max_db_bytes;
    m.store = storage::OpenJobStore(options.data_dir + "/matscan.db", store_options);
    m.planner = std::make_unique<Planner>(*m.store, *m.blobs, DefaultAnalysisSettings(),
                                        [&m](const std::string& sha) { return m.MakeBlobDurable(sha); });
  } catch (const std::exception& e) {
    throw CoordinatorError(e.what());
  }
  m.socket.set(zmq::sockopt::linger, 0);
  m.socket.set(zmq::sockopt::router_mandatory, 1);
  m.socket.set(zmq::sockopt::maxmsgsize, jobs::kMaxFrameBytes);
  m.socket.set(zmq::sockopt::sndhwm, 100000);
  m.socket.set(zmq::sockopt::rcvhwm, 100000);
  try {
    m.socket.bind(options.bind);
  } catch (const zmq::error_t& e) {
    throw CoordinatorError("--bind " + options.bind + ": " + e.what());
  }
  m.endpoint = m.socket.get(zmq::sockopt::last_endpoint);
  for (const storage::LeasedTask& t : m.store->LeasedTasks()) m.recovering[t.id] = t;
  m.recovery_deadline = Clock::now() + 2 * m.Liveness();
  m.counters["leases_recovering"] = m.recovering.size();
}

Coordinator::~Coordinator() = default;

std::string Coordinator::endpoint() const { return impl_->endpoint; }

bool Coordinator::curve() const { return impl_->zap != nullptr; }

std::map<std::string, uint64_t> Coordinator::Counters() const { return impl_->counters; }

void Coordinator::Run(const std::atomic<bool>& stop) {
  Impl& m = *impl_;
  while (!stop.load()) {
    zmq::pollitem_t items[2] = {{static_cast<void*>(m.socket), 0, ZMQ_POLLIN, 0}, {}};
    if (m.zap) items[1] = {static_cast<void*>(m.zap->socket()), 0, ZMQ_POLLIN, 0};
    try {
      zmq::poll(items, m.zap ? 2 : 1,
                std::chrono::milliseconds(std::min(100, m.options.heartbeat_ms / 4 + 1)));
      // Handshakes first: an accepted peer's messages then arrive in this turn.
      while (m.zap) {
        const std::optional<bool> accepted = m.zap->AnswerOne();
        if (!accepted) break;
        m.Count(*accepted ? "zap_accepted" : "zap_refused");
      }
    } catch (const zmq::error_t& e) {
      if (e.num() == EINTR) continue;
      throw CoordinatorError(std::string("poll: ") + e.what());
    }
    m.Turn();
  }
}

}  // namespace matscan::coordinator
