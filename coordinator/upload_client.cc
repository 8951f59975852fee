#include "coordinator/upload_client.h"

#include <sys/stat.h>

#include <functional>
#include <memory>
#include <optional>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "capture.pb.h"
#include "coordinator/wire.h"
#include "proto/message_io.h"
#include "storage/blob_store.h"

namespace matscan::jobs {
namespace {

using Clock = std::chrono::steady_clock;

struct File {
  std::string name, path, sha256;
  uint64_t size = 0;
};

// The connection: a DEALER replaced by a fresh one whenever a reply is late
// (MDP's rule: never reuse a socket that may replay to a dead peer).
class Connection {
 public:
  Connection(const UploadOptions& o, UploadReport* report)
      : options_(o), report_(report), deadline_(Clock::now() + o.give_up_after) {}

  // Sends `request` until its reply (same request id) arrives.
  Envelope Call(Envelope request, const std::function<void(Envelope&, uint64_t)>& set_id) {
    for (int attempt = 0;; ++attempt) {
      if (Clock::now() > deadline_) {
        throw UploadError("coordinator " + options_.endpoint + ": no reply within " +
                          std::to_string(options_.give_up_after.count()) + " ms");
      }
      if (!socket_) {
        socket_ = std::make_unique<zmq::socket_t>(ConnectDealer(context_, options_.endpoint));
      }
      const uint64_t id = next_id_++;
      set_id(request, id);
      Send(*socket_, request);
      const auto until = Clock::now() + options_.reply_timeout;
      while (Clock::now() < until) {
        Envelope reply;
        Refusal refusal;
        const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now());
        if (!Receive(*socket_, left, &reply, &refusal)) break;
        if (refusal != Refusal::kNone) continue;
        if (reply.has_disconnect()) break;  // our session is over: a new socket
        if (RequestIdOf(reply) == id) return reply;
      }
      socket_.reset();
      ++report_->reconnects;
      std::this_thread::sleep_for(std::chrono::milliseconds(std::min(1000, 100 << std::min(attempt, 3))));
    }
  }

 private:
  static uint64_t RequestIdOf(const Envelope& e) {
    if (e.has_blob_state()) return e.blob_state().request_id();
    if (e.has_submit_ack()) return e.submit_ack().request_id();
    if (e.has_error()) return e.error().request_id();
    return 0;
  }

  const UploadOptions& options_;
  UploadReport* report_;
  Clock::time_point deadline_;
  zmq::context_t context_{1};
  std::unique_ptr<zmq::socket_t> socket_;
  uint64_t next_id_ = 1;
};

[[noreturn]] void Refused(const Error& e, const std::string& what) {
  throw UploadError(what + ": the coordinator refused it (" + Error::Code_Name(e.code()) + ": " + e.message() + ")");
}

void UploadFile(Connection& c, const File& f, const UploadOptions& o, UploadReport* report) {
  Envelope query;
  query.mutable_blob_query()->set_sha256(f.sha256);
  query.mutable_blob_query()->set_size(f.size);
  const auto set_query_id = [](Envelope& e, uint64_t id) { e.mutable_blob_query()->set_request_id(id); };
  Envelope state = c.Call(query, set_query_id);
  bool first = true;
  for (int bad_checksums = 0;;) {
    if (state.has_error()) {
      if (state.error().code() == Error::BAD_CHECKSUM && ++bad_checksums < 3) {
        state = c.Call(query, set_query_id);
        continue;
      }
      Refused(state.error(), f.path);
    }
    if (!state.has_blob_state()) throw UploadError(f.path + ": unexpected reply " + state.DebugString());
    const BlobState& s = state.blob_state();
    if (s.stored()) {
      if (first) ++report->files_already_stored;
      return;
    }
    if (first) report->bytes_resumed += s.received();
    first = false;
    const uint64_t offset = s.received();
    if (offset >= f.size) {  // everything arrived but it is not stored: ask again
      state = c.Call(query, set_query_id);
      continue;
    }
    const uint64_t length = std::min<uint64_t>(o.chunk_bytes, f.size - offset);
    std::string data;
    try {
      data = storage::BlobStore::ReadFileRange(f.path, offset, length);
    } catch (const storage::BlobError& e) {
      throw UploadError(e.what());
    }
    if (data.size() != length) throw UploadError(f.path + ": changed while it was uploaded");
    Envelope chunk;
    UploadChunk* u = chunk.mutable_upload_chunk();
    u->set_sha256(f.sha256);
    u->set_size(f.size);
    u->set_offset(offset);
    u->set_data(std::move(data));
    report->bytes_sent += length;
    state = c.Call(chunk, [](Envelope& e, uint64_t id) { e.mutable_upload_chunk()->set_request_id(id); });
  }
}

}  // namespace

std::string UploadOptions::Check() const {
  if (endpoint.empty()) return "endpoint is empty";
  if (batch.empty()) return "batch is empty";
  if (chunk_bytes < 1 || chunk_bytes > kMaxChunkBytes) return "chunk_bytes must be in 1..1048576";
  if (reply_timeout.count() <= 0) return "reply_timeout must be > 0";
  if (give_up_after.count() <= 0) return "give_up_after must be > 0";
  return "";
}

UploadReport UploadCapture(const std::string& dir, const UploadOptions& options) {
  if (const std::string e = options.Check(); !e.empty()) throw UploadError("upload options: " + e);
  const auto start = Clock::now();
  UploadReport report;
  const std::string manifest_path = dir + "/capture.txtpb";
  CaptureManifest manifest;
  std::string manifest_text;
  try {
    manifest_text = ReadFileToString(manifest_path);
    FromText(manifest_text, &manifest, manifest_path);
  } catch (const MessageIoError& e) {
    throw UploadError(e.what());
  }
  if (manifest.state() != CaptureManifest::COMPLETE) {
    throw UploadError(manifest_path + ": the capture is not COMPLETE (state " +
                      CaptureManifest::State_Name(manifest.state()) + ")");
  }
  report.object = manifest.object();
  std::vector<File> files;
  for (const CapturedFrame& frame : manifest.frames()) {
    File f;
    f.name = frame.file();
    f.path = dir + "/" + frame.file();
    try {
      f.sha256 = storage::Sha256OfFile(f.path);
    } catch (const storage::BlobError& e) {
      throw UploadError(e.what());
    }
    if (!frame.sha256().empty() && frame.sha256() != f.sha256) {
      throw UploadError(f.path + ": its SHA-256 differs from the manifest's (the file changed or is corrupt)");
    }
    struct stat st;
    if (::stat(f.path.c_str(), &st) != 0) throw UploadError(f.path + ": cannot stat");
    f.size = static_cast<uint64_t>(st.st_size);
    report.bytes_total += f.size;
    files.push_back(std::move(f));
  }
  report.files = files.size();
  Connection c(options, &report);
  for (const File& f : files) UploadFile(c, f, options, &report);

  Envelope submit;
  Submit* s = submit.mutable_submit();
  s->set_batch(options.batch);
  s->set_object(manifest.object());
  s->set_manifest(manifest_text);
  s->set_priority(options.priority);
  for (const File& f : files) {
    CaptureFile* cf = s->add_files();
    cf->set_name(f.name);
    cf->set_sha256(f.sha256);
    cf->set_size(f.size);
  }
  for (int missing_rounds = 0;; ++missing_rounds) {
    Envelope reply = c.Call(submit, [](Envelope& e, uint64_t id) { e.mutable_submit()->set_request_id(id); });
    if (reply.has_error()) {
      // A coordinator restored from before our uploads lost nothing it
      // acknowledged, but may lack what it never acknowledged: send again.
      if (reply.error().code() == Error::MISSING_BLOBS && missing_rounds < 2) {
        for (const File& f : files) UploadFile(c, f, options, &report);
        continue;
      }
      Refused(reply.error(), dir);
    }
    if (!reply.has_submit_ack()) throw UploadError(dir + ": unexpected reply " + reply.DebugString());
    const SubmitAck& ack = reply.submit_ack();
    report.object_id = ack.object_id();
    report.capture_id = ack.capture_id();
    report.capture_sha256 = ack.capture_sha256();
    report.duplicate = ack.duplicate();
    break;
  }
  report.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return report;
}

}  // namespace matscan::jobs
