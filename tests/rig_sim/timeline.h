#pragma once
// Timing checks that hold in every interleaving of the test and the
// simulator, however loaded the machine.
//
// A request to the simulator is carried out at one instant between the
// moment it was sent and the moment its answer arrived, [sent, answered],
// whenever either side was scheduled. So a change of state seen by polling
// happened after the `sent` of the last poll that did not see it and at or
// before the `answered` of the first poll that did: an interval, narrow when
// the polls are prompt, wide when they are late, never wrong. A contract
// duration is checked against the difference of two such intervals, and
// fails only when no instants inside them could meet the contract. The
// interval's width is the measured poll granularity: the upper bound of every
// check is derived from what was measured, not assumed.

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

namespace matscan::testing {

// Seconds on the test's monotonic clock (the simulator's axis too).
inline double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// The instants an event can have happened at: (lo, hi].
struct Interval {
  double lo = -std::numeric_limits<double>::infinity();
  double hi = std::numeric_limits<double>::infinity();
  double width() const { return hi - lo; }
  std::string str() const {
    std::ostringstream s;
    s << "(" << lo << ", " << hi << "]";
    return s.str();
  }
};

// later - earlier, for instants known to lie in `later` and `earlier`.
inline Interval Difference(const Interval& later, const Interval& earlier) {
  return {later.lo - earlier.hi, later.hi - earlier.lo};
}

// Whether some duration in the measured interval lies in [min, max].
inline ::testing::AssertionResult Admits(const Interval& measured, double min, double max) {
  if (measured.hi >= min && measured.lo <= max) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "measured " << measured.str() << " s (width " << measured.width()
                                       << " s), contract [" << min << ", " << max << "] s";
}

// Polls of a process that goes through numbered stages in order (0, 1, 2...);
// stage -1 marks a state the contract does not allow.
class Timeline {
 public:
  struct Poll {
    double sent, answered;
    int stage;
    std::string what;  // the raw state, for messages
  };

  void Add(double sent, double answered, int stage, std::string what = "") {
    polls_.push_back({sent, answered, stage, std::move(what)});
  }
  const std::vector<Poll>& polls() const { return polls_; }
  int last_stage() const { return polls_.empty() ? -1 : polls_.back().stage; }

  // Every poll saw an allowed state and the stages never went back.
  ::testing::AssertionResult Monotone() const {
    for (size_t i = 0; i < polls_.size(); ++i) {
      if (polls_[i].stage < 0 || (i > 0 && polls_[i].stage < polls_[i - 1].stage)) {
        return ::testing::AssertionFailure() << "poll " << i << " saw " << polls_[i].what << " (stage "
                                             << polls_[i].stage << ") after stage "
                                             << (i > 0 ? polls_[i - 1].stage : -1);
      }
    }
    return ::testing::AssertionSuccess();
  }

  // When stage k was entered: after the sent of the last poll before it, at
  // or before the answered of the first poll at or past it (`after`: a
  // lower bound known otherwise, e.g. the command that started it all).
  Interval Entered(int k, double after = -std::numeric_limits<double>::infinity()) const {
    Interval i{after, std::numeric_limits<double>::infinity()};
    for (const Poll& p : polls_) {
      if (p.stage < k) i.lo = std::max(i.lo, p.sent);
      if (p.stage >= k) i.hi = std::min(i.hi, p.answered);
    }
    return i;
  }

 private:
  std::vector<Poll> polls_;
};

}  // namespace matscan::testing
