// The wire protocol of proto/PROTOCOL.md, clause by clause, against the real
// matscan-coordinator on an ephemeral loopback port (libzmq's test_spec_*
// style). Waits are bounded generously and never assert a duration.

#include <gtest/gtest.h>

#include <functional>
#include <random>
#include <set>
#include <stdexcept>

#include "proto/message_io.h"
#include "tests/coordinator/coordinator_process.h"

namespace matscan::testing {
namespace {

using std::chrono::milliseconds;

// Short intervals so that liveness clauses are seen in test time.
const std::vector<std::string> kFast = {"--heartbeat-ms", "100", "--liveness", "3",
                                        "--backoff-ms",   "10"};

uint64_t g_next_request = 1;

StatusReply Status(Peer& peer, uint64_t object_id = 0) {
  Envelope e;
  const uint64_t id = g_next_request++;
  e.mutable_status()->set_request_id(id);
  e.mutable_status()->set_object_id(object_id);
  std::optional<Envelope> r = peer.Request(e, id);
  if (!r || !r->has_status_reply()) throw std::runtime_error("no STATUS reply");
  return r->status_reply();
}

uint64_t Value(const google::protobuf::RepeatedPtrField<Counter>& counters,
               const std::string& name) {
  for (const Counter& c : counters) {
    if (c.name() == name) return c.value();
  }
  return 0;
}

uint64_t CounterOf(Peer& peer, const std::string& name) {
  return Value(Status(peer).counters(), name);
}
uint64_t TasksIn(Peer& peer, const std::string& state) {
  return Value(Status(peer).tasks_by_state(), state);
}

void SubmitNoops(Peer& peer, int n, bool fail = false, int priority = 0) {
  Envelope e;
  const uint64_t id = g_next_request++;
  SubmitTasks* s = e.mutable_submit_tasks();
  s->set_request_id(id);
  s->set_kind("noop");
  s->set_priority(priority);
  NoopInput input;
  input.set_fail(fail);
  for (int i = 0; i < n; ++i) s->add_inputs(input.SerializeAsString());
  std::optional<Envelope> r = peer.Request(e, id);
  ASSERT_TRUE(r && r->has_done()) << (r ? r->DebugString() : "no reply");
  EXPECT_EQ(r->done().tasks_changed(), static_cast<uint32_t>(n));
}

Envelope ReadyMessage(const std::string& id, uint64_t incarnation, uint32_t slots) {
  Envelope e;
  Ready* r = e.mutable_ready();
  r->set_worker_id(id);
  r->set_incarnation(incarnation);
  r->set_slots(slots);
  r->set_host("test");
  return e;
}

Envelope HeartbeatMessage() {
  Envelope e;
  e.mutable_heartbeat();
  return e;
}

Envelope ResultMessage(const Assign& a, bool ok, bool retryable = true) {
  Envelope e;
  Result* r = e.mutable_result();
  r->set_task_id(a.task_id());
  r->set_attempt(a.attempt());
  r->set_ok(ok);
  r->set_retryable(retryable);
  if (!ok) r->set_error("failed on purpose");
  return e;
}

Envelope ProgressMessage(const Assign& a) {
  Envelope e;
  e.mutable_progress()->set_task_id(a.task_id());
  e.mutable_progress()->set_attempt(a.attempt());
  return e;
}

bool IsAssign(const Envelope& e) { return e.has_assign(); }

// Until `done()` or `timeout`: polls (STATUS through `client`) every 10 ms.
bool WaitFor(const std::function<bool()>& done, milliseconds timeout = milliseconds(20000)) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!done()) {
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::sleep_for(milliseconds(10));
  }
  return true;
}

// A --max-db-mb 1 database filled with 100 KB tasks (priority -1: after the
// one `w` holds) until one request is refused. Meanwhile `w` heartbeats and
// renews `held`'s lease, so that on a loaded machine it is not declared lost
// (nor its lease expired) while the database fills.
struct Filled {
  std::optional<Envelope> refusal;
  Envelope refused;
  uint64_t accepted = 0;  // tasks, besides the one held
};
Filled FillDatabase(Peer& client, Peer& w, const Assign& held) {
  Filled f;
  for (int i = 0; i < 100 && !f.refusal; ++i) {
    w.Send(HeartbeatMessage());
    w.Send(ProgressMessage(held));
    Envelope e;
    const uint64_t id = g_next_request++;
    SubmitTasks* s = e.mutable_submit_tasks();
    s->set_request_id(id);
    s->set_kind("noop");
    s->set_priority(-1);
    for (int k = 0; k < 10; ++k)
      s->add_inputs(NoopInput().SerializeAsString() + "\x7a\x90\x4e" + std::string(10000, 'x'));
    std::optional<Envelope> r = client.Request(e, id);
    if (!r) throw std::runtime_error("no reply to SUBMIT_TASKS");
    if (r->has_error()) {
      f.refusal = r;
      f.refused = e;
    } else if (!r->has_done()) {
      throw std::runtime_error("SUBMIT_TASKS: " + r->DebugString());
    } else {
      f.accepted += r->done().tasks_changed();
    }
  }
  return f;
}
bool IsDisconnect(const Envelope& e) { return e.has_disconnect(); }

class Protocol : public ::testing::Test {
 protected:
  void Start(std::vector<std::string> extra = kFast) {
    coordinator_ = std::make_unique<CoordinatorProcess>(dir_.path() + "/data", extra);
  }
  void TearDown() override {
    if (coordinator_) {
      EXPECT_EQ(coordinator_->Terminate(), 0) << "the coordinator did not stop cleanly";
    }
  }
  TempDir dir_;
  std::unique_ptr<CoordinatorProcess> coordinator_;
};

// §1 Binding: port 0 is an ephemeral port, printed once bound.
TEST_F(Protocol, PrintsTheEphemeralEndpointItBound) {
  Start();
  const std::string& ep = coordinator_->endpoint();
  ASSERT_EQ(ep.rfind("tcp://127.0.0.1:", 0), 0u) << ep;
  EXPECT_GT(std::stoi(ep.substr(16)), 0);
  Peer client(ep);
  EXPECT_EQ(Status(client).workers(), 0u);
}

// §1 Without CURVE keys only loopback is bound.
TEST_F(Protocol, RefusesANonLoopbackBind) {
  const std::string log = dir_.path() + "/refuse.log";
  EXPECT_EQ(RunToExit({MATSCAN_COORDINATOR_PATH, "--data", dir_.path() + "/d", "--bind",
                       "tcp://0.0.0.0:0"},
                      log),
            1);
  EXPECT_EQ(RunToExit({MATSCAN_COORDINATOR_PATH, "--bind", "tcp://127.0.0.1:0"}, log), 2)
      << "no --data";
}

// §3 Worker messages before READY are out of order: DISCONNECT, counted.
TEST_F(Protocol, HeartbeatBeforeReadyIsDroppedAndCounted) {
  Start();
  Peer w(coordinator_->endpoint());
  w.Send(HeartbeatMessage());
  std::optional<Envelope> r = w.Receive();
  ASSERT_TRUE(r && r->has_disconnect()) << (r ? r->DebugString() : "nothing");
  Peer client(coordinator_->endpoint());
  EXPECT_EQ(CounterOf(client, "dropped_out_of_order"), 1u);
}

// §3 READY twice on one connection is out of order.
TEST_F(Protocol, ReadyTwiceIsDropped) {
  Start();
  Peer w(coordinator_->endpoint());
  w.Send(ReadyMessage("w1", 1, 1));
  w.Send(ReadyMessage("w1", 1, 1));
  ASSERT_TRUE(w.ReceiveUntil(IsDisconnect));
  Peer client(coordinator_->endpoint());
  EXPECT_EQ(CounterOf(client, "dropped_out_of_order"), 1u);
  EXPECT_EQ(Status(client).workers(), 0u);
}

// §3.3 The same worker on a new connection ends the old session; the same
// incarnation keeps the tasks it lists as running, another one does not.
TEST_F(Protocol, ReconnectingWorkerKeepsWhatItStillRuns) {
  Start();
  Peer client(coordinator_->endpoint());
  SubmitNoops(client, 2);
  Peer first(coordinator_->endpoint());
  first.Send(ReadyMessage("w1", 7, 1));
  std::optional<Envelope> a = first.ReceiveUntil(IsAssign);
  ASSERT_TRUE(a);
  // A new connection of the same incarnation, still running the task.
  Peer second(coordinator_->endpoint());
  Envelope ready = ReadyMessage("w1", 7, 1);
  TaskRef* ref = ready.mutable_ready()->add_running();
  ref->set_task_id(a->assign().task_id());
  ref->set_attempt(a->assign().attempt());
  second.Send(ready);
  second.Send(ResultMessage(a->assign(), true));
  std::optional<Envelope> next = second.ReceiveUntil([&](const Envelope& e) {
    if (e.has_heartbeat()) second.Send(HeartbeatMessage());
    return e.has_assign();
  });
  ASSERT_TRUE(next);
  EXPECT_NE(next->assign().task_id(), a->assign().task_id()) << "the kept task was assigned again";
  EXPECT_EQ(CounterOf(client, "results_accepted"), 1u);
  EXPECT_EQ(CounterOf(client, "leases_lost"), 0u);
  // A new incarnation (the process restarted): its old leases are lost.
  Peer third(coordinator_->endpoint());
  third.Send(ReadyMessage("w1", 8, 1));
  std::optional<Envelope> again = third.ReceiveUntil([&](const Envelope& e) {
    if (e.has_heartbeat()) third.Send(HeartbeatMessage());
    return e.has_assign();
  });
  ASSERT_TRUE(again);
  EXPECT_EQ(again->assign().task_id(), next->assign().task_id());
  EXPECT_EQ(again->assign().attempt(), 2u);
  EXPECT_EQ(CounterOf(client, "leases_lost"), 1u);
}

// §3 READY with fields out of range is malformed.
TEST_F(Protocol, ReadyWithoutSlotsIsMalformed) {
  Start();
  Peer w(coordinator_->endpoint());
  w.Send(ReadyMessage("w1", 1, 0));
  ASSERT_TRUE(w.ReceiveUntil(IsDisconnect));
  Peer client(coordinator_->endpoint());
  EXPECT_EQ(CounterOf(client, "dropped_malformed"), 1u);
}

// §4 The coordinator heartbeats an idle worker; the worker's messages keep it alive.
TEST_F(Protocol, HeartbeatsAnIdleWorker) {
  Start();
  Peer w(coordinator_->endpoint());
  w.Send(ReadyMessage("w1", 1, 1));
  for (int i = 0; i < 3; ++i) {
    std::optional<Envelope> r = w.Receive();
    ASSERT_TRUE(r) << "no heartbeat " << i;
    EXPECT_TRUE(r->has_heartbeat()) << r->DebugString();
    w.Send(HeartbeatMessage());
  }
  Peer client(coordinator_->endpoint());
  EXPECT_EQ(Status(client).workers(), 1u);
}

// §4 A worker silent for liveness intervals is dead: told so, its task re-issued.
TEST_F(Protocol, ASilentWorkersTaskIsReissuedToAnother) {
  Start();
  Peer client(coordinator_->endpoint());
  SubmitNoops(client, 1);
  Peer silent(coordinator_->endpoint());
  silent.Send(ReadyMessage("silent", 1, 1));
  std::optional<Envelope> first = silent.ReceiveUntil(IsAssign);
  ASSERT_TRUE(first);
  EXPECT_EQ(first->assign().attempt(), 1u);
  Peer other(coordinator_->endpoint());
  other.Send(ReadyMessage("other", 1, 1));
  // The silent one never answers: it gets DISCONNECT, the other (which
  // heartbeats all along) the task.
  bool silent_dropped = false;
  std::optional<Envelope> second;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while ((!silent_dropped || !second) && std::chrono::steady_clock::now() < deadline) {
    std::optional<Envelope> s = silent.Receive(milliseconds(5));
    if (s && s->has_disconnect()) silent_dropped = true;
    std::optional<Envelope> e = other.Receive(milliseconds(5));
    if (e && e->has_assign()) second = e;
    other.Send(HeartbeatMessage());
  }
  ASSERT_TRUE(silent_dropped);
  ASSERT_TRUE(second) << "the task was not re-issued: " << Status(client).DebugString();
  EXPECT_EQ(second->assign().task_id(), first->assign().task_id());
  EXPECT_EQ(second->assign().attempt(), 2u);
  // The dead worker's late result is ignored (its session is over): it is
  // dropped (or counted stale) before the live worker answers, so the one
  // result accepted below can only be the live worker's.
  const uint64_t refused_before =
      CounterOf(client, "dropped_out_of_order") + CounterOf(client, "results_stale");
  silent.Send(ResultMessage(first->assign(), true));
  for (int i = 0;
       i < 500 && CounterOf(client, "dropped_out_of_order") + CounterOf(client, "results_stale") ==
                      refused_before;
       ++i) {
    other.Send(HeartbeatMessage());
    std::this_thread::sleep_for(milliseconds(20));
  }
  ASSERT_EQ(CounterOf(client, "dropped_out_of_order") + CounterOf(client, "results_stale"),
            refused_before + 1)
      << "the dead worker's late result was not refused";
  EXPECT_EQ(CounterOf(client, "results_accepted"), 0u);
  other.Send(ResultMessage(second->assign(), true));
  for (int i = 0; i < 200 && TasksIn(client, "DONE") == 0; ++i)
    std::this_thread::sleep_for(milliseconds(20));
  EXPECT_EQ(TasksIn(client, "DONE"), 1u);
  EXPECT_EQ(CounterOf(client, "results_accepted"), 1u);
  EXPECT_EQ(CounterOf(client, "workers_lost"), 1u);
}

// §5 Credit: never more tasks at a worker than its free slots.
TEST_F(Protocol, NeverMoreTasksThanFreeSlots) {
  Start();
  Peer client(coordinator_->endpoint());
  SubmitNoops(client, 10);
  Peer w(coordinator_->endpoint());
  w.Send(ReadyMessage("w1", 1, 2));
  std::vector<Assign> assigned;
  // Two heartbeats in a row prove idle dispatch turns passed with tasks pending.
  auto collect_until_two_heartbeats = [&] {
    int heartbeats = 0;
    while (heartbeats < 2) {
      std::optional<Envelope> e = w.Receive();
      ASSERT_TRUE(e) << "the coordinator went quiet";
      if (e->has_heartbeat()) {
        ++heartbeats;
        w.Send(HeartbeatMessage());
      } else if (e->has_assign()) {
        assigned.push_back(e->assign());
      }
    }
  };
  collect_until_two_heartbeats();
  ASSERT_EQ(assigned.size(), 2u);
  w.Send(ResultMessage(assigned[0], true));
  collect_until_two_heartbeats();
  EXPECT_EQ(assigned.size(), 3u) << "one result frees exactly one slot";
  std::set<uint64_t> ids;
  for (const Assign& a : assigned) ids.insert(a.task_id());
  EXPECT_EQ(ids.size(), 3u);
}

// §5 A rush object jumps the queue: higher priority first.
TEST_F(Protocol, HigherPriorityIsAssignedFirst) {
  Start();
  Peer client(coordinator_->endpoint());
  SubmitNoops(client, 3, false, 0);
  SubmitNoops(client, 1, false, 9);
  Peer w(coordinator_->endpoint());
  w.Send(ReadyMessage("w1", 1, 1));
  std::optional<Envelope> a = w.ReceiveUntil(IsAssign);
  ASSERT_TRUE(a);
  EXPECT_EQ(a->assign().task_id(), 4u);
}

// §6 A result frees the slot and is stored once; a late result of an
// earlier attempt, or a repeated one, is ignored and counted.
TEST_F(Protocol, OneResultPerTask) {
  Start();
  Peer client(coordinator_->endpoint());
  SubmitNoops(client, 1);
  Peer w(coordinator_->endpoint());
  w.Send(ReadyMessage("w1", 1, 1));
  std::optional<Envelope> a = w.ReceiveUntil(IsAssign);
  ASSERT_TRUE(a);
  w.Send(ResultMessage(a->assign(), true));
  w.Send(ResultMessage(a->assign(), true));
  Assign old = a->assign();
  old.set_attempt(old.attempt() + 7);
  w.Send(ResultMessage(old, false));
  for (int i = 0; i < 200 && CounterOf(client, "results_stale") < 2; ++i)
    std::this_thread::sleep_for(milliseconds(20));
  EXPECT_EQ(CounterOf(client, "results_accepted"), 1u);
  EXPECT_EQ(CounterOf(client, "results_stale"), 2u);
  EXPECT_EQ(TasksIn(client, "DONE"), 1u);
  EXPECT_EQ(Status(client).workers(), 1u) << "a stale result is not a protocol violation";
}

// §6 A failing task is retried with backoff and ends DEAD after --max-attempts.
TEST_F(Protocol, PoisonTaskEndsDead) {
  std::vector<std::string> args = kFast;
  args.insert(args.end(), {"--max-attempts", "3"});
  Start(args);
  Peer client(coordinator_->endpoint());
  SubmitNoops(client, 1, /*fail=*/true);
  Peer w(coordinator_->endpoint());
  w.Send(ReadyMessage("w1", 1, 1));
  for (uint32_t attempt = 1; attempt <= 3; ++attempt) {
    std::optional<Envelope> a = w.ReceiveUntil([&](const Envelope& e) {
      if (e.has_heartbeat()) w.Send(HeartbeatMessage());
      return e.has_assign();
    });
    ASSERT_TRUE(a) << "attempt " << attempt;
    EXPECT_EQ(a->assign().attempt(), attempt);
    w.Send(ResultMessage(a->assign(), false));
  }
  for (int i = 0; i < 200 && TasksIn(client, "DEAD") == 0; ++i)
    std::this_thread::sleep_for(milliseconds(20));
  EXPECT_EQ(TasksIn(client, "DEAD"), 1u);
  EXPECT_EQ(CounterOf(client, "tasks_dead"), 1u);
}

// §7 Malformed, unknown and oversized messages: the peer is dropped and
// counted; the coordinator serves on.
TEST_F(Protocol, MalformedMessagesDropThePeerAndTheCoordinatorServesOn) {
  Start();
  Peer client(coordinator_->endpoint());
  struct Case {
    std::vector<std::string> frames;
    const char* counter;
  };
  Envelope assign;  // only the coordinator sends ASSIGN
  assign.mutable_assign()->set_task_id(1);
  Envelope big;
  big.mutable_upload_chunk()->set_request_id(1);
  big.mutable_upload_chunk()->set_sha256(std::string(64, 'a'));
  big.mutable_upload_chunk()->set_size(2 << 20);
  big.mutable_upload_chunk()->set_data(std::string(jobs::kMaxChunkBytes + 1, 'x'));
  const std::vector<Case> cases = {
      {{"just one frame"}, "dropped_malformed"},
      {{"MDPW01", HeartbeatMessage().SerializeAsString()}, "dropped_malformed"},
      {{jobs::kProtocol, "\xff\xff\xff\xff garbage"}, "dropped_malformed"},
      {{jobs::kProtocol, HeartbeatMessage().SerializeAsString(), "extra"}, "dropped_malformed"},
      {{jobs::kProtocol, ""}, "dropped_unknown"},  // no body at all
      {{jobs::kProtocol, std::string("\xf8\x06\x01", 3)},
       "dropped_unknown"},  // field 111: a newer body
      {{jobs::kProtocol, assign.SerializeAsString()}, "dropped_unknown"},
      {{jobs::kProtocol, big.SerializeAsString()}, "dropped_oversized"},
  };
  std::map<std::string, uint64_t> expected;
  for (const Case& c : cases) {
    Peer bad(coordinator_->endpoint());
    bad.SendRaw(c.frames);
    std::optional<Envelope> r = bad.ReceiveUntil(IsDisconnect);
    EXPECT_TRUE(r) << c.counter << ": no DISCONNECT";
    ++expected[c.counter];
    EXPECT_EQ(CounterOf(client, c.counter), expected[c.counter]) << c.counter;
  }
  // A frame beyond ZMQ_MAXMSGSIZE: libzmq closes that connection.
  {
    Peer huge(coordinator_->endpoint());
    huge.SendRaw({jobs::kProtocol, std::string(jobs::kMaxFrameBytes + 1, 'y')});
    EXPECT_FALSE(huge.Receive(milliseconds(300)));
  }
  EXPECT_TRUE(coordinator_->Alive());
  EXPECT_EQ(Status(client).request_id() > 0, true);
}

// §7 Random frames from many peers never stop the coordinator.
TEST_F(Protocol, RandomFramesNeverStopIt) {
  Start();
  std::mt19937 rng(11);
  for (int round = 0; round < 20; ++round) {
    Peer fuzz(coordinator_->endpoint());
    for (int m = 0; m < 10; ++m) {
      std::vector<std::string> frames(1 + rng() % 3);
      for (std::string& f : frames) {
        f.resize(rng() % 64);
        for (char& c : f) c = static_cast<char>(rng());
      }
      if (rng() % 2) frames[0] = jobs::kProtocol;
      fuzz.SendRaw(frames);
    }
  }
  Peer client(coordinator_->endpoint());
  const StatusReply s = Status(client);
  EXPECT_GT(Value(s.counters(), "messages_received"), 0u);
  EXPECT_TRUE(coordinator_->Alive());
}

// §8 Client requests carry a request id the reply repeats; bad fields get an
// Error reply and the client is not dropped.
TEST_F(Protocol, BadRequestsGetAnErrorNotADrop) {
  Start();
  Peer client(coordinator_->endpoint());
  Envelope q;
  q.mutable_blob_query()->set_request_id(77);
  q.mutable_blob_query()->set_sha256("not-a-sha");
  std::optional<Envelope> r = client.Request(q, 77);
  ASSERT_TRUE(r && r->has_error());
  EXPECT_EQ(r->error().code(), Error::BAD_REQUEST);
  Envelope st;
  st.mutable_status()->set_request_id(78);
  st.mutable_status()->set_object_id(999);
  r = client.Request(st, 78);
  ASSERT_TRUE(r && r->has_error());
  EXPECT_EQ(r->error().code(), Error::NOT_FOUND);
  Envelope cancel;
  cancel.mutable_cancel()->set_request_id(79);
  cancel.mutable_cancel()->set_object_id(999);
  r = client.Request(cancel, 79);
  ASSERT_TRUE(r && r->has_error());
  EXPECT_EQ(r->error().code(), Error::NOT_FOUND);
  EXPECT_EQ(CounterOf(client, "dropped_malformed"), 0u);
}

// §9 SIGTERM keeps leases in flight; the worker's READY after the restart
// lists what it still runs, its lease is kept and its result accepted.
TEST_F(Protocol, RestartKeepsLeasesOfAWorkerThatComesBack) {
  Start();
  const std::string endpoint = coordinator_->endpoint();
  {
    Peer client(endpoint);
    SubmitNoops(client, 1);
  }
  Assign assigned;
  {
    Peer w(endpoint);
    w.Send(ReadyMessage("w1", 5, 1));
    std::optional<Envelope> a = w.ReceiveUntil(IsAssign);
    ASSERT_TRUE(a);
    assigned = a->assign();
  }
  ASSERT_EQ(coordinator_->Terminate(), 0);
  coordinator_ = std::make_unique<CoordinatorProcess>(dir_.path() + "/data", kFast, endpoint);
  Peer w(endpoint);
  Envelope ready = ReadyMessage("w1", 5, 1);
  TaskRef* ref = ready.mutable_ready()->add_running();
  ref->set_task_id(assigned.task_id());
  ref->set_attempt(assigned.attempt());
  w.Send(ready);
  w.Send(ResultMessage(assigned, true));
  Peer client(endpoint);
  for (int i = 0; i < 200 && TasksIn(client, "DONE") == 0; ++i)
    std::this_thread::sleep_for(milliseconds(20));
  EXPECT_EQ(TasksIn(client, "DONE"), 1u);
  EXPECT_EQ(CounterOf(client, "leases_adopted"), 1u);
  EXPECT_EQ(CounterOf(client, "tasks_assigned"), 0u) << "a DONE-bound task was run again";
}

// §9 A lease whose worker does not come back after a restart is re-issued.
TEST_F(Protocol, RestartReissuesLeasesOfWorkersThatDoNotReturn) {
  Start();
  const std::string endpoint = coordinator_->endpoint();
  {
    Peer client(endpoint);
    SubmitNoops(client, 1);
    Peer w(endpoint);
    w.Send(ReadyMessage("gone", 1, 1));
    ASSERT_TRUE(w.ReceiveUntil(IsAssign));
  }
  ASSERT_EQ(coordinator_->Kill(), 128 + SIGKILL);
  coordinator_ = std::make_unique<CoordinatorProcess>(dir_.path() + "/data", kFast, endpoint);
  Peer w(endpoint);
  std::optional<Envelope> a;
  w.Send(ReadyMessage("new", 1, 1));
  a = w.ReceiveUntil([&](const Envelope& e) {
    if (e.has_heartbeat()) w.Send(HeartbeatMessage());
    return e.has_assign();
  });
  ASSERT_TRUE(a);
  EXPECT_EQ(a->assign().attempt(), 2u);
}

// §7.4 Storage full: a request that needs room the database does not have
// (--max-db-mb) gets ERROR STORAGE_FULL naming the file and changes nothing;
// the peer is kept and the coordinator serves on; a RESULT it cannot store
// leaves the task leased, to run again. With room again (a restart with a
// larger cap) the same request is taken and the task completes, once.
TEST_F(Protocol, AFullDatabaseRefusesWithStorageFullAndChangesNothing) {
  // A liveness of 5 s: the worker heartbeats while the database fills, but a
  // loaded machine must not have it declared lost (its RESULT then dropped
  // as out of order instead of refused for room).
  Start({"--heartbeat-ms", "100", "--liveness", "50", "--backoff-ms", "10", "--max-db-mb", "1"});
  const std::string endpoint = coordinator_->endpoint();
  Peer client(endpoint);
  SubmitNoops(client, 1);
  Peer w(endpoint);
  w.Send(ReadyMessage("w1", 1, 1));
  std::optional<Envelope> a = w.ReceiveUntil(IsAssign);
  ASSERT_TRUE(a);
  const Filled filled = FillDatabase(client, w, a->assign());
  ASSERT_TRUE(filled.refusal) << "the database never filled up";
  const std::optional<Envelope>& refusal = filled.refusal;
  const Envelope& refused = filled.refused;
  const uint64_t accepted = 1 + filled.accepted;
  EXPECT_EQ(refusal->error().code(), Error::STORAGE_FULL);
  EXPECT_NE(refusal->error().message().find("matscan.db is full (--max-db-mb 1)"),
            std::string::npos)
      << refusal->error().message();
  // Nothing of the refused request is stored; the peer is kept (it is answered).
  const StatusReply status = Status(client);
  EXPECT_EQ(Value(status.tasks_by_state(), "PENDING") + Value(status.tasks_by_state(), "LEASED"),
            accepted);
  EXPECT_EQ(Value(status.counters(), "storage_full_refused"), 1u);
  EXPECT_GE(Value(status.counters(), "storage_full"), 1u);
  // The worker still holds its one task, at its first attempt.
  EXPECT_EQ(Value(status.tasks_by_state(), "LEASED"), 1u);
  EXPECT_EQ(Value(status.counters(), "tasks_assigned"), 1u);
  EXPECT_EQ(Value(status.counters(), "leases_lost"), 0u);
  EXPECT_EQ(Value(status.counters(), "leases_expired"), 0u);
  // A result that cannot be stored: no reply, the task stays leased at the
  // same attempt. Counted by the refusal path only (results_refused).
  Envelope result = ResultMessage(a->assign(), true);
  result.mutable_result()->set_output(std::string(200000, 'o'));
  w.Send(result);
  ASSERT_TRUE(WaitFor([&] { return CounterOf(client, "results_refused") == 1; }))
      << "the RESULT was not refused for room";
  const StatusReply after = Status(client);
  EXPECT_EQ(Value(after.counters(), "storage_full_refused"), 2u);
  EXPECT_EQ(Value(after.counters(), "results_stale"), 0u);
  EXPECT_EQ(Value(after.counters(), "dropped_out_of_order"), 0u);
  EXPECT_EQ(Value(after.counters(), "leases_lost"), 0u);
  EXPECT_EQ(Value(after.counters(), "tasks_assigned"), 1u);
  EXPECT_EQ(Value(after.tasks_by_state(), "LEASED"), 1u);
  EXPECT_EQ(Value(after.tasks_by_state(), "DONE"), 0u);
  EXPECT_TRUE(coordinator_->Alive());
  // Room again.
  ASSERT_EQ(coordinator_->Terminate(), 0);
  std::vector<std::string> larger = kFast;
  larger.insert(larger.end(), {"--max-db-mb", "64"});
  coordinator_ = std::make_unique<CoordinatorProcess>(dir_.path() + "/data", larger, endpoint);
  std::optional<Envelope> r = client.Request(refused, refused.submit_tasks().request_id());
  ASSERT_TRUE(r && r->has_done()) << (r ? r->DebugString() : "no reply");
  // The task whose result was refused stayed leased: it is re-issued (its
  // worker did not come back) at a later attempt and completes, once.
  Peer w2(endpoint);
  w2.Send(ReadyMessage("w2", 1, 1));
  bool reissued = false;
  for (int i = 0; i < 2000 && !reissued; ++i) {
    // Heartbeats answered: it may wait for the recovery with nothing to do.
    std::optional<Envelope> next = w2.ReceiveUntil([&](const Envelope& e) {
      if (e.has_heartbeat()) w2.Send(HeartbeatMessage());
      return e.has_assign();
    });
    ASSERT_TRUE(next) << "no more tasks and the refused one was not re-issued";
    if (next->assign().task_id() == a->assign().task_id()) {
      // One attempt later: the restart's recovery (its worker did not return).
      EXPECT_EQ(next->assign().attempt(), a->assign().attempt() + 1);
      reissued = true;
    }
    w2.Send(ResultMessage(next->assign(), true));
  }
  EXPECT_TRUE(reissued);
  const uint64_t all = accepted + static_cast<uint64_t>(refused.submit_tasks().inputs_size());
  for (int i = 0; i < 1000 && TasksIn(client, "DONE") < all; ++i) {
    std::optional<Envelope> next = w2.ReceiveUntil(
        [&](const Envelope& e) {
          if (e.has_heartbeat()) w2.Send(HeartbeatMessage());
          return e.has_assign();
        },
        milliseconds(200));
    if (next) w2.Send(ResultMessage(next->assign(), true));
  }
  EXPECT_EQ(TasksIn(client, "DONE"), all);
}

// §7.4 A RESULT refused for room does not cost an attempt: with
// --max-attempts 1 its lease runs out and the task runs again (not DEAD), and
// a result that fits is then taken.
TEST_F(Protocol, AResultRefusedForRoomDoesNotCostAnAttempt) {
  Start({"--heartbeat-ms", "100", "--liveness", "50", "--backoff-ms", "10", "--max-attempts", "1",
         "--lease-ms", "2000", "--max-db-mb", "1"});
  const std::string endpoint = coordinator_->endpoint();
  Peer client(endpoint);
  SubmitNoops(client, 1);
  Peer w(endpoint);
  w.Send(ReadyMessage("w1", 1, 1));
  std::optional<Envelope> a = w.ReceiveUntil(IsAssign);
  ASSERT_TRUE(a);
  ASSERT_TRUE(FillDatabase(client, w, a->assign()).refusal) << "the database never filled up";
  Envelope result = ResultMessage(a->assign(), true);
  result.mutable_result()->set_output(std::string(200000, 'o'));
  w.Send(result);
  ASSERT_TRUE(WaitFor([&] { return CounterOf(client, "results_refused") == 1; }))
      << "the RESULT was not refused for room";
  // Its lease runs out (no PROGRESS): the same task again, to the same worker.
  std::optional<Envelope> again = w.ReceiveUntil([&](const Envelope& e) {
    if (e.has_heartbeat()) w.Send(HeartbeatMessage());
    return e.has_assign();
  });
  ASSERT_TRUE(again) << "the task was not run again";
  EXPECT_EQ(again->assign().task_id(), a->assign().task_id());
  EXPECT_EQ(again->assign().attempt(), a->assign().attempt() + 1);
  const StatusReply status = Status(client);
  EXPECT_EQ(Value(status.tasks_by_state(), "DEAD"), 0u);
  EXPECT_EQ(Value(status.counters(), "leases_refused_retried"), 1u);
  EXPECT_EQ(Value(status.counters(), "leases_expired"), 0u);
  // A result with room for it is taken.
  w.Send(ResultMessage(again->assign(), true));
  ASSERT_TRUE(WaitFor([&] { return CounterOf(client, "results_accepted") == 1; }));
  EXPECT_EQ(TasksIn(client, "DEAD"), 0u);
  EXPECT_TRUE(coordinator_->Alive());
}

TEST_F(Protocol, MaxDbMbIsChecked) {
  EXPECT_EQ(
      RunToExit({MATSCAN_COORDINATOR_PATH, "--data", dir_.path() + "/data", "--max-db-mb", "-1"},
                dir_.path() + "/usage.log"),
      2);
  EXPECT_NE(ReadFileToString(dir_.path() + "/usage.log").find("--max-db-mb"), std::string::npos);
}

}  // namespace
}  // namespace matscan::testing
