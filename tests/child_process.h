#pragma once
// A real program started by the tests: posix_spawn (no shell) with its
// standard streams redirected, stopped by its own pid and always reaped. One
// piece for the simulator, the agent and the CLI runs of the process tests.

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

extern char** environ;

namespace matscan::testing {

// Where the child's standard streams go. A file path (truncated, or appended
// to with `append`) or a descriptor of ours (dup'ed onto the stream; create
// pipes with O_CLOEXEC so the child keeps only the dup). Unset: inherited.
struct ChildIo {
  int stdin_fd = -1, stdout_fd = -1;
  std::string stdout_path, stderr_path;
  bool append = false;
};

class Child {
 public:
  // argv[0] is the program's path. Throws std::runtime_error naming it.
  Child(std::vector<std::string> argv, const ChildIo& io = {}) {
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    const int flags = O_WRONLY | O_CREAT | (io.append ? O_APPEND : O_TRUNC);
    if (io.stdin_fd >= 0) posix_spawn_file_actions_adddup2(&actions, io.stdin_fd, 0);
    if (io.stdout_fd >= 0) posix_spawn_file_actions_adddup2(&actions, io.stdout_fd, 1);
    if (!io.stdout_path.empty()) posix_spawn_file_actions_addopen(&actions, 1, io.stdout_path.c_str(), flags, 0644);
    if (!io.stderr_path.empty()) posix_spawn_file_actions_addopen(&actions, 2, io.stderr_path.c_str(), flags, 0644);
    std::vector<char*> args;
    for (std::string& a : argv) args.push_back(a.data());
    args.push_back(nullptr);
    const int rc = posix_spawn(&pid_, args[0], &actions, nullptr, args.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    if (rc != 0) {
      pid_ = -1;
      throw std::runtime_error("cannot start " + argv[0]);
    }
  }
  ~Child() { Kill(); }
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;

  void Signal(int sig) {
    if (pid_ > 0) ::kill(pid_, sig);
  }
  // Its pid while it runs (not reaped yet), else -1.
  pid_t pid() const { return pid_; }

  // Blocks until it exits: its exit code, or 128 + the signal that ended it.
  int Wait() {
    if (pid_ <= 0) return status_;
    int status = 0;
    ::waitpid(pid_, &status, 0);
    return Reaped(status);
  }

  // Reaps it if it has exited (so a later signal never reaches a stranger).
  bool Alive() {
    if (pid_ <= 0) return false;
    int status = 0;
    if (::waitpid(pid_, &status, WNOHANG) != pid_) return true;
    Reaped(status);
    return false;
  }

  // SIGTERM, then SIGKILL after `grace`; its exit code as Wait().
  int Terminate(std::chrono::milliseconds grace) {
    Signal(SIGTERM);
    const auto deadline = std::chrono::steady_clock::now() + grace;
    while (Alive()) {
      if (std::chrono::steady_clock::now() > deadline) return Kill();
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return status_;
  }

  int Kill() {
    Signal(SIGKILL);
    return Wait();
  }

 private:
  int Reaped(int status) {
    status_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    pid_ = -1;
    return status_;
  }

  pid_t pid_ = -1;
  int status_ = -1;
};

// Runs a program to its end with stdout and stderr appended to `log`; its
// exit code (as Child::Wait), or -1 if it could not start.
inline int RunToExit(std::vector<std::string> argv, const std::string& log) {
  ChildIo io;
  io.stdout_path = io.stderr_path = log;
  io.append = true;
  try {
    return Child(std::move(argv), io).Wait();
  } catch (const std::runtime_error&) {
    return -1;
  }
}

}  // namespace matscan::testing
