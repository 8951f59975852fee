#include "rig_agent/sim/rig_sim.h"

#include <poll.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "ops/cli/args.h"
#include "proto/message_io.h"
#include "rig_agent/sim/camera_server.h"
#include "rig_agent/sim/modbus_server.h"
#include "rig_agent/sim/render.h"
#include "rig_agent/sim/rig_model.h"
#include "rig_agent/sim/scene.h"

namespace matscan {
namespace {

const char kHelp[] =
    "usage: matscan-rig-sim --scene F [--modbus HOST:PORT] [--camera ENDPOINT] [--time-scale X] [flags]\n\n"
    "The simulated turntable rig: a Modbus TCP rig controller (unit id 1, the register\n"
    "map of ARCHITECTURE.md) and a ZeroMQ REP camera that renders the scene as the rig\n"
    "physically shows it at each trigger. Prints each bound endpoint on a line of its\n"
    "own, then serves until SIGINT/SIGTERM or 'quit' on stdin.\n\n"
    "  --scene F              a matscan.Scene (rig_agent/sim/scenes/*.txtpb)\n"
    "  --modbus HOST:PORT     controller address, dotted IPv4 (default 127.0.0.1:0 = a free port)\n"
    "  --camera ENDPOINT      camera endpoint (default tcp://127.0.0.1:*)\n"
    "  --time-scale X         multiply every physical duration of the rig by X (default 1;\n"
    "                         0.01 = a hundred times faster). The watchdog stays in real ms.\n"
    "  --size WxH             render at another size (intrinsics scaled), e.g. 640x480\n"
    "  --threads N            render threads (default: all cores)\n"
    "  --seed N               camera noise and controller randomness (default: the scene's seed)\n"
    "  --initial-angle DEG    where the table stands at power-up, before homing (default: the scene's)\n"
    "  --frame-log F          append one JSON line per capture: the rig state the frame shows\n"
    "  --write-calibration F  write the calibration the camera renders with (.txtpb/.json/.pb)\n"
    "  --max-clients N        Modbus connections at once (default 16)\n"
    "  --verbose              log refused Modbus frames to stderr\n"
    "fault injection:\n"
    "  --stall-probability P  each move stalls part way (fault 0x10, HOMED clears, POSITION slips)\n"
    "  --drop-probability P   each request: the connection is closed instead of answered\n"
    "  --delay-probability P  each request: the reply comes --delay-ms late (default 1500)\n"
    "  --busy-probability P   each request: exception 0x06 (busy) without executing it\n"
    "  --estop-after S        press the emergency stop S real seconds after start\n"
    "  --fault-clear-ms MS    a slow controller: CLEAR_FAULT takes effect MS physical ms later\n"
    "  --camera-delay-ms MS   a slow camera: each reply comes MS real ms after its trigger\n"
    "console (stdin): estop on | estop off | stall | drop | pause MS | status | quit\n\n"
    "examples:\n"
    "  matscan-rig-sim --scene rig_agent/sim/scenes/shoe.txtpb\n"
    "  matscan-rig-sim --scene rig_agent/sim/scenes/robot_toy.txtpb --modbus 127.0.0.1:1502 \\\n"
    "      --camera tcp://127.0.0.1:5560 --time-scale 0.05 --size 640x480\n"
    "  matscan-rig-sim --scene shoe.txtpb --stall-probability 0.2 --busy-probability 0.05\n\n"
    "exit status: 0 stopped by signal or quit, 1 bad scene or cannot bind, 2 bad usage\n";

using cli::UsageError;

double Probability(cli::Args& args, const std::string& flag) {
  const double p = args.Double(flag, 0);
  if (!(p >= 0 && p <= 1)) throw UsageError(flag + " must be in 0..1");
  return p;
}

std::atomic<bool> g_stop{false};
extern "C" void OnSignal(int) { g_stop = true; }

std::string Describe(const RigSnapshot& s) {
  char buf[256];
  std::snprintf(buf, sizeof(buf), "angle %.4f deg, POSITION %d, status 0x%02x, fault 0x%02x, last_done_seq %u%s",
                s.angle_deg, s.position, s.status, s.fault_code, s.last_done_seq,
                s.emergency_stop ? ", EMERGENCY STOP pressed" : "");
  return buf;
}

}  // namespace

int RunRigSim(const std::vector<std::string>& argv) {
  if (cli::PrintHelpIfAsked(argv, kHelp)) return 0;
  cli::Args args(argv);
  const std::string scene_path = args.Require("--scene");
  const std::string modbus_address = args.Value("--modbus", "127.0.0.1:0");
  const std::string camera_endpoint = args.Value("--camera", "tcp://127.0.0.1:*");
  const double time_scale = args.Double("--time-scale", 1.0);
  if (!(time_scale > 0 && time_scale <= 1000)) throw UsageError("--time-scale must be in (0, 1000]");
  uint32_t width = 0, height = 0;
  if (const auto size = args.Value("--size")) cli::ParseSize("--size", *size, &width, &height);
  const long long threads = args.Int("--threads", 0);
  if (threads < 0 || threads > 256) throw UsageError("--threads must be in 0..256");
  const long long seed_flag = args.Int("--seed", -1);
  const double initial_angle = args.Double("--initial-angle", -1);
  const std::string frame_log = args.Value("--frame-log", "");
  const std::string calibration_out = args.Value("--write-calibration", "");
  const long long max_clients = args.Int("--max-clients", 16);
  const bool verbose = args.Flag("--verbose");
  ModbusFaults faults;
  faults.drop_probability = Probability(args, "--drop-probability");
  faults.delay_probability = Probability(args, "--delay-probability");
  faults.delay_ms = args.Double("--delay-ms", 1500);
  faults.busy_probability = Probability(args, "--busy-probability");
  const double stall = Probability(args, "--stall-probability");
  const double estop_after = args.Double("--estop-after", -1);
  const double fault_clear_ms = args.Double("--fault-clear-ms", 0);
  if (!(fault_clear_ms >= 0 && fault_clear_ms <= 60000)) throw UsageError("--fault-clear-ms must be in 0..60000");
  const double camera_delay_ms = args.Double("--camera-delay-ms", 0);
  if (!(camera_delay_ms >= 0 && camera_delay_ms <= 600000)) {
    throw UsageError("--camera-delay-ms must be in 0..600000");
  }
  args.Finish();

  const cli::HostPort modbus_at = cli::ParseHostPort("--modbus", modbus_address, /*allow_zero=*/true);
  ModbusServerOptions modbus_options;
  modbus_options.host = modbus_at.host;
  modbus_options.port = modbus_at.port;
  modbus_options.max_clients = static_cast<int>(max_clients);
  modbus_options.verbose = verbose;
  if (std::string e = modbus_options.Check(); !e.empty()) throw UsageError("--modbus: " + e);

  // From here on a failure is the scene's or the machine's: exit 1.
  const Scene scene = LoadScene(scene_path, width, height);
  if (!calibration_out.empty()) WriteMessage(calibration_out, scene.calibration());
  const uint64_t seed = seed_flag >= 0 ? static_cast<uint64_t>(seed_flag) : scene.seed();
  faults.seed = seed + 1;
  modbus_options.faults = faults;
  if (std::string e = faults.Check(); !e.empty()) throw UsageError("fault flags: " + e);

  RenderOptions render_options;
  render_options.threads = static_cast<int>(threads);
  render_options.keep_linear = false;  // the camera sends pixels only
  Renderer renderer(scene, render_options);

  RigModelOptions model_options;
  model_options.lights = scene.calibration().lights_size();
  model_options.patterns = renderer.pattern_count();
  model_options.time_scale = time_scale;
  model_options.projector_settle_ms = scene.controller().projector_settle_ms();
  model_options.initial_angle_deg = initial_angle >= 0 ? initial_angle : scene.controller().initial_angle_deg();
  model_options.light_ramp_ms = static_cast<uint16_t>(scene.controller().light_ramp_ms());
  model_options.stall_probability = stall;
  model_options.fault_clear_ms = fault_clear_ms;
  model_options.seed = seed;
  if (std::string e = model_options.Check(); !e.empty()) throw UsageError(e);
  const auto start = std::chrono::steady_clock::now();
  RigModel rig(model_options, [start] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  });

  ModbusServer modbus(&rig, modbus_options);
  CameraServerOptions camera_options;
  camera_options.endpoint = camera_endpoint;
  camera_options.frame_log = frame_log;
  camera_options.seed = seed;
  camera_options.reply_delay_ms = camera_delay_ms;
  CameraServer camera(&rig, &renderer, camera_options);

  ::signal(SIGPIPE, SIG_IGN);
  struct sigaction action {};
  action.sa_handler = OnSignal;
  ::sigaction(SIGINT, &action, nullptr);
  ::sigaction(SIGTERM, &action, nullptr);

  std::printf("modbus %s\ncamera %s\n", modbus.endpoint().c_str(), camera.endpoint().c_str());
  std::fflush(stdout);

  const auto started = std::chrono::steady_clock::now();
  bool estop_done = estop_after < 0;
  bool stdin_open = true;
  std::string pending;
  while (!g_stop) {
    if (!estop_done &&
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count() >= estop_after) {
      rig.SetEmergencyStop(true);
      estop_done = true;
      std::fprintf(stderr, "matscan-rig-sim: emergency stop pressed (--estop-after)\n");
    }
    pollfd p{0, POLLIN, 0};
    const int rc = stdin_open ? ::poll(&p, 1, 50) : (std::this_thread::sleep_for(std::chrono::milliseconds(50)), 0);
    if (rc <= 0) continue;
    char buf[256];
    const ssize_t n = ::read(0, buf, sizeof(buf));
    if (n <= 0) {
      stdin_open = false;  // no console: serve on
      continue;
    }
    pending.append(buf, static_cast<size_t>(n));
    size_t newline;
    while ((newline = pending.find('\n')) != std::string::npos) {
      std::istringstream line(pending.substr(0, newline));
      pending.erase(0, newline + 1);
      std::string word, arg;
      line >> word >> arg;
      if (word.empty()) continue;
      if (word == "quit" || word == "exit") {
        g_stop = true;
      } else if (word == "estop" && (arg == "on" || arg == "off")) {
        rig.SetEmergencyStop(arg == "on");
        std::printf("ok estop %s\n", arg.c_str());
      } else if (word == "stall") {
        rig.StallNow();
        std::printf("ok stall\n");
      } else if (word == "pause" && !arg.empty() && std::strtod(arg.c_str(), nullptr) > 0 &&
                 std::strtod(arg.c_str(), nullptr) <= 600000) {
        modbus.PauseFor(std::strtod(arg.c_str(), nullptr));
        std::printf("ok pause %s\n", arg.c_str());
      } else if (word == "drop") {
        modbus.DropAllConnections();
        std::printf("ok drop\n");
      } else if (word == "status") {
        const ModbusServerStats s = modbus.stats();
        std::printf(
            "ok %s; modbus connections %llu refused %llu requests %llu exceptions %llu other_unit %llu "
            "malformed %llu dropped %llu delayed %llu busy %llu; captures %llu\n",
            Describe(rig.Snapshot()).c_str(), static_cast<unsigned long long>(s.connections),
            static_cast<unsigned long long>(s.refused_clients), static_cast<unsigned long long>(s.requests),
            static_cast<unsigned long long>(s.exceptions), static_cast<unsigned long long>(s.other_unit),
            static_cast<unsigned long long>(s.malformed), static_cast<unsigned long long>(s.dropped),
            static_cast<unsigned long long>(s.delayed), static_cast<unsigned long long>(s.busy_injected),
            static_cast<unsigned long long>(camera.captures()));
      } else {
        std::printf("error unknown command '%s' (estop on|off, stall, drop, pause MS (1..600000), status, quit)\n", word.c_str());
      }
      std::fflush(stdout);
    }
    if (pending.size() > 4096) pending.clear();
  }
  camera.Stop();
  modbus.Stop();
  return 0;
}

}  // namespace matscan
