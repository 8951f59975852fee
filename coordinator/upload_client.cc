#include "coordinator/upload_client.h"

#include <sys/stat.h>

#include <functional>
#include <memory>
#include <optional>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "capture.pb.h"
#include "coordinator/client_connection.h"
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

void UploadFile(ClientConnection& c, const File& f, const UploadOptions& o, UploadReport* report) {
  try {
    const ClientConnection::BlobUpload u = c.UploadBlob(
        f.sha256, f.size,
        [&](uint64_t offset, uint64_t length) {
          return storage::BlobStore::ReadFileRange(f.path, offset, length);
        },
        o.chunk_bytes, f.path);
    if (u.already_stored) ++report->files_already_stored;
    report->bytes_resumed += u.resumed;
    report->bytes_sent += u.sent;
  } catch (const ClientError& e) {
    throw UploadError(e.what());
  } catch (const storage::BlobError& e) {
    throw UploadError(e.what());
  }
}

}  // namespace

std::string UploadOptions::Check() const {
  if (endpoint.empty()) return "endpoint is empty";
  if (batch.empty()) return "batch is empty";
  if (chunk_bytes < 1 || chunk_bytes > kMaxChunkBytes) return "chunk_bytes must be in 1..1048576";
  if (reply_timeout.count() <= 0) return "reply_timeout must be > 0";
  if (give_up_after.count() <= 0) return "give_up_after must be > 0";
  if (train_material.empty() && !train_family.empty()) return "--family needs --train";
  if (train_material.size() > 256 || train_family.size() > 256) return "--train, --family: at most 256 characters";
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
      throw UploadError(
          f.path + ": its SHA-256 differs from the manifest's (the file changed or is corrupt)");
    }
    struct stat st;
    if (::stat(f.path.c_str(), &st) != 0) throw UploadError(f.path + ": cannot stat");
    f.size = static_cast<uint64_t>(st.st_size);
    report.bytes_total += f.size;
    files.push_back(std::move(f));
  }
  report.files = files.size();
  ClientConnection c(options.endpoint, options.reply_timeout, options.give_up_after, options.curve);
  for (const File& f : files) UploadFile(c, f, options, &report);

  Envelope submit;
  Submit* s = submit.mutable_submit();
  s->set_batch(options.batch);
  s->set_object(manifest.object());
  s->set_manifest(manifest_text);
  s->set_priority(options.priority);
  s->set_train_material(options.train_material);
  s->set_train_family(options.train_family);
  for (const File& f : files) {
    CaptureFile* cf = s->add_files();
    cf->set_name(f.name);
    cf->set_sha256(f.sha256);
    cf->set_size(f.size);
  }
  StorageFullWait full(options.give_up_after);
  for (int missing_rounds = 0;; ++missing_rounds) {
    Envelope reply;
    try {
      reply = c.Call(submit);
    } catch (const ClientError& e) {
      throw UploadError(e.what());
    }
    if (reply.has_error()) {
      // A coordinator restored from before our uploads lost nothing it
      // acknowledged, but may lack what it never acknowledged: send again.
      if (reply.error().code() == Error::MISSING_BLOBS && missing_rounds < 2) {
        for (const File& f : files) UploadFile(c, f, options, &report);
        continue;
      }
      if (reply.error().code() == Error::STORAGE_FULL && full.Wait()) {
        --missing_rounds;
        continue;
      }
      throw UploadError(dir + ": the coordinator refused it (" +
                        Error::Code_Name(reply.error().code()) + ": " + reply.error().message() +
                        ")");
    }
    if (!reply.has_submit_ack())
      throw UploadError(dir + ": unexpected reply " + reply.DebugString());
    const SubmitAck& ack = reply.submit_ack();
    report.object_id = ack.object_id();
    report.capture_id = ack.capture_id();
    report.capture_sha256 = ack.capture_sha256();
    report.duplicate = ack.duplicate();
    break;
  }
  report.reconnects = c.reconnects();
  report.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return report;
}

}  // namespace matscan::jobs
