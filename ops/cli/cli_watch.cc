// matscan watch: the dashboard of `matscan status`, live. On a terminal it is
// redrawn in place (ANSI cursor moves, no curses) with a progress bar per
// running object and one for the batch; otherwise one line is appended each
// time it changes. It ends when the batch has no ACTIVE object left.

#include <signal.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <thread>

#include "ops/cli/cli.h"
#include "ops/cli/dashboard_view.h"
#include "ops/cli/key_flags.h"
#include "ops/cli/table.h"
#include "proto/message_io.h"

namespace matscan::cli {
namespace {

const char kWatchHelp[] =
    "usage: matscan watch (--coordinator ENDPOINT | --data DIR) [--batch B] [--forever] [--json]\n"
    "                     [--interval-ms N] [--server-key F.pub --key F.key]\n\n"
    "What `matscan status` shows, live: on a terminal the screen is redrawn in place\n"
    "every interval, with a progress bar for the batch (objects ended of all) and one\n"
    "per running object (its tasks done of those planned so far, and its stage); when\n"
    "stdout is not a terminal, one line is appended whenever it changes. It exits 0\n"
    "when the batch ends (no object of it, or of any batch without --batch, is\n"
    "uploaded or running), or never with --forever. Ctrl-C stops it, restoring the\n"
    "cursor (exit 130).\n\n"
    "  --coordinator ENDPOINT  ask a running coordinator\n"
    "  --data DIR       read DIR/matscan.db directly (read-only; --db FILE: any file)\n"
    "  --batch B        only batch B\n"
    "  --forever        keep watching after the batch ends\n"
    "  --json           one JSON object a line per refresh (as `matscan status --json`)\n"
    "  --interval-ms N  between refreshes [1000]\n"
    MATSCAN_KEY_FLAGS_HELP "\n"
    "examples:\n"
    "  matscan watch --coordinator tcp://127.0.0.1:5600 --batch evening\n"
    "  matscan watch --data /var/lib/matscan --forever --interval-ms 5000\n\n"
    "exit status: 0 the batch ended, 1 no answer or no such database or batch, 2 bad usage,\n"
    "130 interrupted\n";

std::atomic<int> g_signal{0};

void OnSignal(int sig) { g_signal = sig; }

// Hides the cursor while it lives (a terminal only) and shows it again, also
// when a failure ends the command.
class HiddenCursor {
 public:
  explicit HiddenCursor(bool tty) : tty_(tty) {
    if (tty_) std::fputs("\x1b[?25l", stdout);
  }
  ~HiddenCursor() {
    if (tty_) {
      std::fputs("\x1b[0m\x1b[?25h", stdout);
      std::fflush(stdout);
    }
  }

 private:
  bool tty_;
};

// `line` cut to `width` visible code points (SGR escapes kept, not counted).
std::string Clip(const std::string& line, int width) {
  std::string out;
  int visible = 0;
  bool cut = false;
  for (size_t i = 0; i < line.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(line[i]);
    if (c == 0x1b) {
      const size_t end = line.find('m', i);
      if (end == std::string::npos) break;
      out.append(line, i, end - i + 1);
      i = end;
      continue;
    }
    if ((c & 0xC0) != 0x80) {
      if (visible == width) {
        cut = true;
        break;
      }
      ++visible;
    }
    out += line[i];
  }
  return cut ? out + "\x1b[0m" : out;
}

// Redraws `text` over the frame drawn before (`*lines` lines above the
// cursor), clipped to the terminal so no line wraps.
void Redraw(const std::string& text, int* lines) {
  winsize ws{};
  int rows = 40, cols = 120;
  if (::ioctl(STDOUT_FILENO, TIOCGWINSZ, &ws) == 0 && ws.ws_row > 0 && ws.ws_col > 0) {
    rows = ws.ws_row;
    cols = ws.ws_col;
  }
  std::vector<std::string> split;
  for (size_t b = 0; b < text.size();) {
    const size_t e = text.find('\n', b);
    split.push_back(text.substr(b, e == std::string::npos ? std::string::npos : e - b));
    b = e == std::string::npos ? text.size() : e + 1;
  }
  const size_t room = static_cast<size_t>(std::max(1, rows - 1));
  if (split.size() > room) {
    const size_t more = split.size() - room + 1;
    split.resize(room - 1);
    split.push_back("... " + std::to_string(more) + " more lines (a taller terminal shows them)");
  }
  std::string frame;
  if (*lines > 0) frame += "\x1b[" + std::to_string(*lines) + "F";  // to the first line drawn
  for (const std::string& l : split) frame += Clip(l, cols - 1) + "\x1b[K\n";
  frame += "\x1b[J";  // whatever the last frame had below
  std::fputs(frame.c_str(), stdout);
  std::fflush(stdout);
  *lines = static_cast<int>(split.size());
}

}  // namespace

int RunWatch(const std::vector<std::string>& argv) {
  if (PrintHelpIfAsked(argv, kWatchHelp)) return 0;
  Args args(argv);
  const DashboardSource source = DashboardSource::FromFlags(args);
  const bool forever = args.Flag("--forever");
  const bool json = args.Flag("--json");
  const long long interval_ms = args.Int("--interval-ms", 1000);
  args.Finish();
  if (interval_ms < 100 || interval_ms > 3600000) throw UsageError("--interval-ms must be in 100..3600000");

  struct sigaction action{};
  action.sa_handler = OnSignal;
  sigemptyset(&action.sa_mask);
  ::sigaction(SIGINT, &action, nullptr);
  ::sigaction(SIGTERM, &action, nullptr);

  const bool tty = ::isatty(STDOUT_FILENO) == 1;
  ViewOptions view;
  view.colour = ColourEnabled(stdout);
  view.title = "matscan watch";
  view.source = source.Describe();
  HiddenCursor cursor(tty && !json);
  int drawn = 0;
  std::string last;  // the last line appended, without its time
  for (;;) {
    const StatusReply reply = source.Fetch();
    const Dashboard& d = reply.dashboard();
    const bool ended = BatchEnded(d);
    if (json) {
      // One JSON object a line per refresh (what `matscan status --json` prints).
      std::printf("%s\n", ToJson(reply, false).c_str());
      std::fflush(stdout);
    } else if (tty) {
      Redraw(DashboardText(d, view) + (ended && !forever ? "\nthe batch ended\n" : ""), &drawn);
    } else {
      const std::string line = DashboardLine(d) + (ended && !forever ? "; the batch ended" : "");
      const std::string what = line.substr(line.find(' ') + 1);
      if (what != last) {
        std::printf("%s\n", line.c_str());
        std::fflush(stdout);
        last = what;
      }
    }
    if (ended && !forever) return 0;
    const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(interval_ms);
    while (g_signal == 0 && std::chrono::steady_clock::now() < until) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    if (g_signal != 0) return 128 + g_signal;
  }
}

}  // namespace matscan::cli
