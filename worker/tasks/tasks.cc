#include "worker/tasks/tasks.h"

#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <stdexcept>
#include <thread>

#include "capture.pb.h"
#include "jobs.pb.h"
#include "proto/message_io.h"
#include "worker/geometry/dataset_builder.h"

namespace matscan::tasks {
namespace {

TaskOutcome Fail(const std::string& error, bool retryable) {
  TaskOutcome o;
  o.error = error;
  o.retryable = retryable;
  return o;
}

TaskOutcome Noop(const std::string& input) {
  NoopInput in;
  if (!in.ParseFromString(input)) return Fail("noop: the input is not a NoopInput", false);
  if (in.sleep_ms() > 0) std::this_thread::sleep_for(std::chrono::milliseconds(in.sleep_ms()));
  if (in.fail()) return Fail("noop: failing as asked", true);
  TaskOutcome o;
  o.ok = true;
  NoopOutput out;
  char host[256] = "";
  ::gethostname(host, sizeof host - 1);
  out.set_worker_id(std::string(host) + ":" + std::to_string(::getpid()));
  o.output = out.SerializeAsString();
  return o;
}

// The capture is rebuilt as a directory of links into the blob cache, so the
// geometry reads it exactly as `matscan dataset` reads a capture on disk.
TaskOutcome Geometry(const std::string& input, BlobAccess& blobs, const std::string& scratch) {
  GeometryInput in;
  if (!in.ParseFromString(input)) return Fail("geometry: the input is not a GeometryInput", false);
  const std::string dir = scratch + "/capture";
  if (::mkdir(scratch.c_str(), 0755) != 0 || ::mkdir(dir.c_str(), 0755) != 0)
    return Fail(dir + ": cannot create", true);
  auto place = [&](const std::string& sha, const std::string& name) {
    if (name.empty() || name.find('/') != std::string::npos || name == "." || name == "..") {
      throw std::invalid_argument("geometry: '" + name + "' is not a plain file name");
    }
    const std::string from = blobs.Path(sha);
    const std::string to = dir + "/" + name;
    if (::link(from.c_str(), to.c_str()) != 0 && ::symlink(from.c_str(), to.c_str()) != 0) {
      throw std::runtime_error(to + ": cannot link the cached blob");
    }
  };
  Dataset d;
  geometry::DatasetReport report;
  try {
    place(in.manifest_sha256(), "capture.txtpb");
    for (const CaptureFile& f : in.files()) place(f.sha256(), f.name());
  } catch (const std::invalid_argument& e) {
    return Fail(e.what(), false);
  } catch (const std::exception& e) {
    return Fail(std::string("geometry: ") + e.what(), true);
  }
  try {
    d = geometry::BuildDataset(dir, geometry::DatasetOptions{}, &report);
  } catch (const std::exception& e) {
    // The capture itself is bad (incomplete, corrupt, no points): another
    // attempt would fail the same way.
    return Fail(std::string("geometry: ") + e.what(), false);
  }
  GeometryOutput out;
  try {
    out.set_dataset_sha256(blobs.Put(d.SerializeAsString()));
  } catch (const std::exception& e) {
    return Fail(std::string("geometry: storing the Dataset: ") + e.what(), true);
  }
  out.set_points(report.fused_points);
  out.set_views(static_cast<uint32_t>(report.views.size()));
  TaskOutcome o;
  o.ok = true;
  o.output = out.SerializeAsString();
  return o;
}

}  // namespace

std::vector<std::string> Kinds() { return {"noop", "geometry"}; }

TaskOutcome RunTask(const std::string& kind, const std::string& input, BlobAccess& blobs,
                    const std::string& scratch) {
  try {
    if (kind == "noop") return Noop(input);
    if (kind == "geometry") return Geometry(input, blobs, scratch);
    return Fail("no task kind '" + kind + "' in this worker", false);
  } catch (const std::exception& e) {
    return Fail(kind + ": " + e.what(), true);
  }
}

}  // namespace matscan::tasks
