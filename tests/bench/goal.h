#pragma once
// One row of the table ops/bench prints at the end: a benchmark's figure, the
// peer measured in the same run, their ratio, the goal and whether it holds.
// Each benchmark prints its own detail as before, and one line per goal:
//
//   goal|<benchmark>|<figure>|<value>|<peer>|<ratio>|<goal>|<ok|MISSED>
//
// which ops/bench collects from every benchmark into one markdown table.
// "-" where there is no peer or ratio.

#include <cstdio>
#include <string>

namespace matscan::bench {

inline std::string Fmt(const char* format, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, v);
  return buf;
}

inline void Goal(const std::string& benchmark, const std::string& figure, const std::string& value,
                 const std::string& peer, const std::string& ratio, const std::string& goal, bool met) {
  std::printf("goal|%s|%s|%s|%s|%s|%s|%s\n", benchmark.c_str(), figure.c_str(), value.c_str(), peer.c_str(),
              ratio.c_str(), goal.c_str(), met ? "ok" : "MISSED");
  std::fflush(stdout);
}

}  // namespace matscan::bench
