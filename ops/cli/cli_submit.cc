// matscan submit | batch submit: upload capture directories on disk to a
// coordinator (one code path; `batch submit` only requires the batch's name).

#include <cstdio>

#include "coordinator/upload_client.h"
#include "ops/cli/cli.h"
#include "ops/cli/key_flags.h"

namespace matscan::cli {
namespace {

const char kHelp[] =
    "usage: matscan submit --coordinator ENDPOINT [--batch NAME] [--priority N]\n"
    "                      [--train MATERIAL [--family F]] [--timeout-ms N]\n"
    "                      [--server-key F.pub --key F.key] [--json] DIR...\n\n"
    "Uploads capture directories (capture.txtpb and its PNG frames, as written by\n"
    "matscan-rig-agent) to a coordinator as one batch, one object per directory\n"
    "(proto/PROTOCOL.md, section 8): each file by its SHA-256 in 1 MiB chunks,\n"
    "verified on arrival; a file the coordinator holds is not sent again, and an\n"
    "upload interrupted by a drop or a restart of either side resumes where the\n"
    "coordinator's copy ends. A directory is done when the coordinator has\n"
    "acknowledged it: every byte fsynced and recorded. A capture submitted twice is\n"
    "stored once (reported as duplicate).\n\n"
    "  --coordinator EP   the coordinator, e.g. tcp://127.0.0.1:5600 (required)\n"
    "  --batch NAME       the batch [default]\n"
    "  --priority N       higher runs first (a rush object) [0]\n"
    "  --train MATERIAL   training scans: each directory is a swatch of MATERIAL; its\n"
    "                     largest region's fitted signature becomes a sample of it in\n"
    "                     the coordinator's training set (created if new) instead of\n"
    "                     being classified\n"
    "  --family F         the new material's family (with --train)\n"
    "  --timeout-ms N     give up on a directory after this long without success [120000]\n"
    MATSCAN_KEY_FLAGS_HELP
    "  --json             one JSON line per directory\n\n"
    "examples:\n"
    "  matscan submit --coordinator tcp://127.0.0.1:5600 --batch evening scans/shoe-*\n"
    "  matscan submit --coordinator tcp://127.0.0.1:5600 --batch swatches --train leather scans/leather-1\n\n"
    "exit status: 0 every directory acknowledged, 1 one failed (the rest are still tried), 2 bad "
    "usage\n";

const char kBatchSubmitHelp[] =
    "usage: matscan batch submit --coordinator ENDPOINT --batch NAME [--priority N]\n"
    "                            [--train MATERIAL [--family F]] [--timeout-ms N]\n"
    "                            [--server-key F.pub --key F.key] [--json] DIR...\n\n"
    "Uploads capture directories to a coordinator as the batch NAME, one object per\n"
    "directory: `matscan submit` with the batch named (see matscan submit --help for\n"
    "the upload). `matscan batch list` then shows the batch's objects by state.\n\n"
    "  --coordinator EP   the coordinator, e.g. tcp://127.0.0.1:5600 (required)\n"
    "  --batch NAME       the batch (required; created on first use)\n"
    "  --priority N       higher runs first (a rush object) [0]\n"
    "  --train MATERIAL   training scans of MATERIAL (see matscan submit --help)\n"
    "  --family F         the new material's family (with --train)\n"
    "  --timeout-ms N     give up on a directory after this long without success [120000]\n"
    MATSCAN_KEY_FLAGS_HELP
    "  --json             one JSON line per directory\n\n"
    "examples:\n"
    "  matscan batch submit --coordinator tcp://127.0.0.1:5600 --batch evening scans/shoe-*\n"
    "  matscan batch list --data /srv/matscan\n\n"
    "exit status: 0 every directory acknowledged, 1 one failed (the rest are still tried), 2 bad "
    "usage\n";

// `program` names the command in the per-directory error lines.
int Submit(const std::vector<std::string>& argv, bool batch_required, const char* program) {
  Args args(argv);
  jobs::UploadOptions options;
  options.endpoint = args.Require("--coordinator");
  options.batch = batch_required ? args.Require("--batch") : args.Value("--batch", options.batch);
  options.priority = static_cast<int>(args.Int("--priority", 0));
  options.train_material = args.Value("--train", "");
  options.train_family = args.Value("--family", "");
  options.give_up_after =
      std::chrono::milliseconds(args.Int("--timeout-ms", options.give_up_after.count()));
  options.curve = ClientKeyFlags(args);
  const bool json = args.Flag("--json");
  const std::vector<std::string> dirs = args.Positionals();
  args.Finish();
  if (dirs.empty()) throw UsageError("no capture directory given");
  if (const std::string e = options.Check(); !e.empty()) throw UsageError(e);

  std::string first_error;
  for (const std::string& dir : dirs) {
    try {
      const jobs::UploadReport r = jobs::UploadCapture(dir, options);
      if (json) {
        std::printf(
            "{\"dir\": \"%s\", \"object\": \"%s\", \"object_id\": %llu, \"capture_id\": %llu, "
            "\"capture_sha256\": \"%s\", \"duplicate\": %s, \"files\": %zu, "
            "\"files_already_stored\": %zu, "
            "\"bytes_total\": %llu, \"bytes_sent\": %llu, \"bytes_resumed\": %llu, \"reconnects\": "
            "%d, "
            "\"seconds\": %.3f}\n",
            dir.c_str(), r.object.c_str(), static_cast<unsigned long long>(r.object_id),
            static_cast<unsigned long long>(r.capture_id), r.capture_sha256.c_str(),
            r.duplicate ? "true" : "false", r.files, r.files_already_stored,
            static_cast<unsigned long long>(r.bytes_total),
            static_cast<unsigned long long>(r.bytes_sent),
            static_cast<unsigned long long>(r.bytes_resumed), r.reconnects, r.seconds);
      } else {
        std::printf(
            "%s: object %s (id %llu), capture %llu%s: %zu files, %.1f MB, %.1f MB sent, %d "
            "reconnects, "
            "%.2f s\n",
            dir.c_str(), r.object.c_str(), static_cast<unsigned long long>(r.object_id),
            static_cast<unsigned long long>(r.capture_id),
            r.duplicate ? " (duplicate: already stored)" : "", r.files, r.bytes_total / 1e6,
            r.bytes_sent / 1e6, r.reconnects, r.seconds);
      }
      std::fflush(stdout);
    } catch (const jobs::UploadError& e) {
      std::fprintf(stderr, "%s: %s\n", program, e.what());
      if (first_error.empty()) first_error = e.what();
    }
  }
  if (!first_error.empty()) throw Failure(first_error);
  return 0;
}

}  // namespace

int RunSubmit(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kHelp)) return 0;
  return Submit(argv, false, "matscan submit");
}

int RunBatchSubmit(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kBatchSubmitHelp)) return 0;
  return Submit(argv, true, "matscan batch submit");
}

}  // namespace matscan::cli
