#include "ops/cli/args.h"

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <exception>

namespace matscan::cli {
namespace {

bool IsFlag(const std::string& s) { return s.size() > 2 && s.compare(0, 2, "--") == 0; }

}  // namespace

Args::Args(std::vector<std::string> argv) {
  for (std::string& a : argv) {
    // --name=value becomes two items.
    const size_t eq = a.find('=');
    if (IsFlag(a) && eq != std::string::npos) {
      items_.push_back({a.substr(0, eq)});
      items_.push_back({a.substr(eq + 1)});
    } else {
      items_.push_back({std::move(a)});
    }
  }
}

int Args::Find(const std::string& flag) const {
  for (size_t i = 0; i < items_.size(); ++i) {
    if (items_[i].text == flag) return static_cast<int>(i);
  }
  return -1;
}

bool Args::Has(const std::string& flag) const { return Find(flag) >= 0; }

bool Args::Flag(const std::string& flag) {
  const int i = Find(flag);
  if (i < 0) return false;
  items_[i].used = true;
  return true;
}

std::optional<std::string> Args::Value(const std::string& flag) {
  const int i = Find(flag);
  if (i < 0) return std::nullopt;
  items_[i].used = true;
  if (i + 1 >= static_cast<int>(items_.size()) || IsFlag(items_[i + 1].text)) {
    throw UsageError(flag + " needs a value");
  }
  items_[i + 1].used = true;
  return items_[i + 1].text;
}

std::string Args::Value(const std::string& flag, const std::string& fallback) {
  return Value(flag).value_or(fallback);
}

std::string Args::Optional(const std::string& flag) {
  std::optional<std::string> v = Value(flag);
  if (v && v->empty()) throw UsageError(flag + ": the value is empty");
  return v.value_or("");
}

std::string Args::Require(const std::string& flag) {
  std::optional<std::string> v = Value(flag);
  if (!v) throw UsageError(flag + " is required");
  return *v;
}

std::vector<std::string> Args::Values(const std::string& flag) {
  std::vector<std::string> out;
  const int i = Find(flag);
  if (i < 0) return out;
  items_[i].used = true;
  for (size_t j = i + 1; j < items_.size() && !IsFlag(items_[j].text); ++j) {
    items_[j].used = true;
    out.push_back(items_[j].text);
  }
  if (out.empty()) throw UsageError(flag + " needs at least one value");
  return out;
}

double Args::Double(const std::string& flag, double fallback) {
  const std::optional<std::string> v = Value(flag);
  if (!v) return fallback;
  char* end = nullptr;
  errno = 0;
  const double d = std::strtod(v->c_str(), &end);
  if (v->empty() || *end != '\0' || errno == ERANGE) {
    throw UsageError(flag + ": '" + *v + "' is not a number");
  }
  return d;
}

long long Args::Int(const std::string& flag, long long fallback) {
  const std::optional<std::string> v = Value(flag);
  if (!v) return fallback;
  char* end = nullptr;
  errno = 0;
  const long long n = std::strtoll(v->c_str(), &end, 10);
  if (v->empty() || *end != '\0' || errno == ERANGE) {
    throw UsageError(flag + ": '" + *v + "' is not an integer");
  }
  return n;
}

std::vector<std::string> Args::Positionals() {
  std::vector<std::string> out;
  for (Item& item : items_) {
    if (item.used) continue;
    if (IsFlag(item.text)) break;
    item.used = true;
    out.push_back(item.text);
  }
  return out;
}

void Args::Finish() {
  for (const Item& item : items_) {
    if (item.used) continue;
    throw UsageError(IsFlag(item.text) ? "unknown flag " + item.text
                                       : "unexpected argument '" + item.text + "'");
  }
}

bool PrintHelpIfAsked(const std::vector<std::string>& args, const char* text) {
  for (const std::string& a : args) {
    if (a == "--help" || a == "-h") {
      std::fputs(text, stdout);
      return true;
    }
  }
  return false;
}

HostPort ParseHostPort(const std::string& flag, const std::string& text, bool allow_zero) {
  const size_t colon = text.rfind(':');
  if (colon == std::string::npos || colon == 0) throw UsageError(flag + " must be HOST:PORT, not '" + text + "'");
  char* end = nullptr;
  errno = 0;
  const long port = std::strtol(text.c_str() + colon + 1, &end, 10);
  if (colon + 1 == text.size() || *end != '\0' || errno == ERANGE || port < (allow_zero ? 0 : 1) || port > 65535) {
    throw UsageError(flag + ": '" + text.substr(colon + 1) + "' is not a port (" + (allow_zero ? "0" : "1") +
                     "..65535)");
  }
  return {text.substr(0, colon), static_cast<int>(port)};
}

void ParseSize(const std::string& flag, const std::string& text, uint32_t* width, uint32_t* height) {
  unsigned a = 0, b = 0;
  char x = 0, extra = 0;
  if (std::sscanf(text.c_str(), "%u%c%u%c", &a, &x, &b, &extra) != 3 || (x != 'x' && x != 'X') || a == 0 ||
      b == 0 || a > 16384 || b > 16384) {
    throw UsageError(flag + ": '" + text + "' is not WIDTHxHEIGHT (1..16384 each)");
  }
  *width = a;
  *height = b;
}

int RunProgram(const std::string& program, int (*body)(const std::vector<std::string>&),
               const std::vector<std::string>& args) {
  try {
    return body(args);
  } catch (const UsageError& e) {
    std::fprintf(stderr, "%s: %s (see %s --help)\n", program.c_str(), e.what(), program.c_str());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: %s\n", program.c_str(), e.what());
    return 1;
  }
}

int RunProgram(const char* program, int (*body)(const std::vector<std::string>&), int argc, char** argv) {
  return RunProgram(std::string(program), body, std::vector<std::string>(argv + 1, argv + argc));
}

}  // namespace matscan::cli
