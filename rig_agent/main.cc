// matscan-rig-agent: drives one capture on a rig (Modbus controller + camera
// endpoint), spooling every frame, and writes the finished capture.

#include <csignal>
#include <cstdio>
#include <filesystem>

#include "coordinator/upload_client.h"
#include "ops/cli/args.h"
#include "ops/cli/key_flags.h"
#include "proto/message_io.h"
#include "rig_agent/capture_session.h"

namespace {

std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop.store(true); }

const char kHelp[] =
    "usage: matscan-rig-agent --rig HOST:PORT --camera ENDPOINT --plan F --object NAME\n"
    "                         (--out DIR | --coordinator ENDPOINT [--batch NAME] [--priority N]\n"
    "                          [--train MATERIAL [--family F]]\n"
    "                          [--server-key F.pub --key F.key])\n"
    "                         [--calibration F] [--spool DIR] [--restart] [--watchdog-ms N] [--json]\n\n"
    "Captures one object on a turntable rig: drives the controller over Modbus TCP\n"
    "(ARCHITECTURE.md, the rig controller contract) and triggers the camera endpoint\n"
    "(ZeroMQ REQ), one frame per planned angle, light and gray-code pattern. Every\n"
    "frame is spooled (fsynced, SHA-256 in the manifest) before the next step; an\n"
    "agent stopped mid-capture (killed, SIGINT) resumes from the spool when run again\n"
    "with the same object and plan. The finished capture is written to --out (a new\n"
    "directory: capture.txtpb and the PNG frames), never a partial one. On a fault or\n"
    "emergency stop the lights and projector go off and the capture is marked aborted\n"
    "with the device's reason; lights and projector are off on every exit.\n"
    "With --coordinator the finished capture is uploaded from the spool\n"
    "(proto/PROTOCOL.md section 8: chunked, resumable, verified) and its spool copy\n"
    "is deleted only once the coordinator has acknowledged it (every byte fsynced and\n"
    "recorded); a failed upload keeps it, and running the agent again uploads it.\n\n"
    "  --rig HOST:PORT      the controller (Modbus TCP, unit id 1)\n"
    "  --camera ENDPOINT    the camera, e.g. tcp://127.0.0.1:5555\n"
    "  --plan F             a matscan.CapturePlan (.txtpb): angles, lights, exposure, mode\n"
    "  --calibration F      a matscan.RigCalibration; else the plan needs none (no structured light)\n"
    "  --object NAME        the object's name (the spool entry's name)\n"
    "  --out DIR            where the finished capture goes (must not exist)\n"
    "  --coordinator EP     upload the finished capture to this coordinator, e.g. tcp://127.0.0.1:5600\n"
    "  --batch NAME         the batch it joins [default]\n"
    "  --priority N         its priority (higher runs first) [0]\n"
    "  --train MATERIAL     a training scan: the object is a swatch of MATERIAL, whose\n"
    "                       fitted sample joins the coordinator's training set\n"
    "  --family F           the new material's family (with --train)\n"
    "  --upload-timeout-ms N  give the upload up after this long without success [120000]\n"
    MATSCAN_KEY_FLAGS_HELP
    "  --spool DIR          the spool [./matscan-spool]\n"
    "  --restart            discard a spooled capture of this object and start again\n"
    "  --watchdog-ms N      the controller's watchdog during the capture [3000]\n"
    "  --timeout-ms N       Modbus response timeout [500]\n"
    "  --json               print the report as JSON\n\n"
    "example:\n"
    "  matscan-rig-agent --rig 127.0.0.1:1502 --camera tcp://127.0.0.1:5555 \\\n"
    "      --plan plan.txtpb --calibration rig.txtpb --object shoe-0001 --out scans/shoe-0001\n\n"
    "exit status: 0 complete, 1 aborted or failed (see the message), 2 bad usage\n";

int Run(const std::vector<std::string>& argv) {
  using namespace matscan;
  using namespace matscan::rig;
  if (cli::PrintHelpIfAsked(argv, kHelp)) return 0;
  cli::Args args(argv);
  const std::string rig_address = args.Require("--rig");
  const std::string camera_endpoint = args.Require("--camera");
  const std::string plan_path = args.Require("--plan");
  const std::optional<std::string> calibration_path = args.Value("--calibration");
  const std::string object = args.Require("--object");
  const std::optional<std::string> out = args.Value("--out");
  const std::optional<std::string> coordinator = args.Value("--coordinator");
  jobs::UploadOptions upload;
  upload.batch = args.Value("--batch", upload.batch);
  upload.priority = static_cast<int>(args.Int("--priority", 0));
  upload.train_material = args.Value("--train", "");
  upload.train_family = args.Value("--family", "");
  upload.give_up_after = std::chrono::milliseconds(args.Int("--upload-timeout-ms", upload.give_up_after.count()));
  upload.curve = cli::ClientKeyFlags(args);
  const std::string spool_root = args.Value("--spool", "matscan-spool");
  const bool restart = args.Flag("--restart");
  SessionOptions session;
  session.watchdog_ms = static_cast<uint16_t>(args.Int("--watchdog-ms", session.watchdog_ms));
  RigClientOptions rig_options;
  rig_options.response_timeout = std::chrono::milliseconds(args.Int("--timeout-ms", 500));
  const bool json = args.Flag("--json");
  args.Finish();
  if (!out && !coordinator) throw cli::UsageError("--out or --coordinator is required");
  if (!coordinator && (!upload.train_material.empty() || !upload.train_family.empty())) {
    throw cli::UsageError("--train and --family need --coordinator");
  }
  if (coordinator) {
    upload.endpoint = *coordinator;
    if (const std::string e = upload.Check(); !e.empty()) throw cli::UsageError(e);
  }

  const cli::HostPort rig_at = cli::ParseHostPort("--rig", rig_address, /*allow_zero=*/false);
  rig_options.host = rig_at.host;
  rig_options.port = rig_at.port;
  if (std::string e = rig_options.Check(); !e.empty()) throw cli::UsageError(e);

  CaptureManifest header;
  header.set_object(object);
  header.set_rig(rig_address);
  try {
    CapturePlan plan;
    ReadMessage(plan_path, &plan);
    if (calibration_path) ReadMessage(*calibration_path, header.mutable_calibration());
    *header.mutable_plan() = CompletePlan(plan, header.calibration());
  } catch (const MessageIoError& e) {
    throw cli::Failure(e.what());
  } catch (const std::invalid_argument& e) {
    throw cli::Failure(plan_path + ": " + e.what());
  }

  Spool spool(spool_root, header, restart);
  if (spool.start() == Spool::Start::kAlreadyComplete) {
    std::fprintf(stderr, "matscan-rig-agent: %s is already complete in the spool; %s it\n", object.c_str(),
                 coordinator ? "uploading" : "exporting");
  } else {
    std::signal(SIGINT, OnSignal);
    std::signal(SIGTERM, OnSignal);
    RigClient rig_client(rig_options);
    CameraClientOptions camera_options;
    camera_options.endpoint = camera_endpoint;
    CameraClient camera(camera_options);
    rig_client.Connect();
    SessionReport report;
    try {
      report = RunCapture(rig_client, camera, spool, session, g_stop);
    } catch (const CaptureInterrupted&) {
      throw cli::Failure("interrupted; lights off; " + std::to_string(spool.manifest().frames_size()) +
                         " frames kept in " + spool.dir() + " (run again to resume)");
    } catch (const CaptureAborted& e) {
      throw cli::Failure(std::string("capture aborted: ") + e.what());
    }
    if (json) {
      std::printf("{\"object\": \"%s\", \"frames_taken\": %zu, \"frames_resumed\": %zu, \"retakes\": %zu, "
                  "\"seconds\": %.3f, \"motion_seconds\": %.3f, \"settle_seconds\": %.3f, \"camera_seconds\": %.3f, "
                  "\"overhead\": %.4f, \"reconnects\": %llu}\n",
                  object.c_str(), report.frames_taken, report.frames_resumed, report.retakes, report.seconds,
                  report.motion_seconds, report.settle_seconds, report.camera_seconds, report.overhead(),
                  static_cast<unsigned long long>(report.reconnects));
    } else {
      std::printf("%s: %zu frames taken, %zu resumed, %zu retaken, %.2f s (motion %.2f, settle %.2f, camera %.2f; "
                  "overhead %.1f%%)\n",
                  object.c_str(), report.frames_taken, report.frames_resumed, report.retakes, report.seconds,
                  report.motion_seconds, report.settle_seconds, report.camera_seconds, 100 * report.overhead());
    }
  }
  if (out) {
    spool.Export(*out);
    std::printf("wrote %s\n", out->c_str());
  }
  if (coordinator) {
    jobs::UploadReport r;
    try {
      r = jobs::UploadCapture(spool.dir(), upload);
    } catch (const jobs::UploadError& e) {
      throw cli::Failure(std::string("upload failed; the capture stays in ") + spool.dir() + " (run again to retry): " +
                         e.what());
    }
    // Acknowledged: every byte is durable on the coordinator; the spool copy can go.
    std::error_code ec;
    std::filesystem::remove_all(spool.dir(), ec);
    if (ec) throw cli::Failure(spool.dir() + ": uploaded, but cannot remove the spool copy (" + ec.message() + ")");
    std::printf("uploaded %s: object %llu, capture %llu%s, %.1f MB sent; spool copy removed\n", object.c_str(),
                static_cast<unsigned long long>(r.object_id), static_cast<unsigned long long>(r.capture_id),
                r.duplicate ? " (duplicate)" : "", r.bytes_sent / 1e6);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return matscan::cli::RunProgram("matscan-rig-agent", Run, argc, argv); }
