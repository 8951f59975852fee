#include "coordinator/dashboard_proto.h"

namespace matscan::jobs {
namespace {

void ToProto(const storage::BatchStatus& b, DashboardBatch* out) {
  out->set_batch_id(static_cast<uint64_t>(b.id));
  out->set_name(b.name);
  DashboardObjects* o = out->mutable_objects();
  o->set_uploaded(static_cast<uint64_t>(b.objects.uploaded));
  o->set_running(static_cast<uint64_t>(b.objects.running));
  o->set_done(static_cast<uint64_t>(b.objects.done));
  o->set_failed(static_cast<uint64_t>(b.objects.failed));
  o->set_cancelled(static_cast<uint64_t>(b.objects.cancelled));
  out->set_tasks_finished(static_cast<uint64_t>(b.tasks_finished));
  out->set_objects_finished(static_cast<uint64_t>(b.objects_finished));
  out->set_rate_window_ms(b.rate_window_ms);
  out->set_objects_per_minute(b.objects_per_minute);
  out->set_estimated_end_ms(b.estimated_end_ms);
}

void ToProto(const storage::FailedTask& f, DashboardFailure* out) {
  out->set_task_id(static_cast<uint64_t>(f.task_id));
  out->set_object_id(static_cast<uint64_t>(f.object_id));
  out->set_object(f.object);
  out->set_batch(f.batch);
  out->set_kind(f.kind);
  out->set_state(f.state);
  out->set_attempts(static_cast<uint32_t>(f.attempts));
  out->set_last_error(f.last_error);
  out->set_finished_ms(f.finished_ms);
}

}  // namespace

void ToProto(const storage::Dashboard& d, Dashboard* out) {
  out->set_now_ms(d.now_ms);
  out->set_window_ms(d.window_ms);
  out->set_batch(d.batch);
  for (const storage::BatchStatus& b : d.batches) ToProto(b, out->add_batches());
  ToProto(d.overall, out->mutable_overall());
  for (const storage::TaskCount& c : d.tasks) {
    DashboardTaskCount* t = out->add_tasks();
    t->set_kind(c.kind);
    t->set_state(c.state);
    t->set_count(static_cast<uint64_t>(c.count));
  }
  for (const storage::WorkerStatus& w : d.workers) {
    DashboardWorker* o = out->add_workers();
    o->set_worker_id(w.worker_id);
    o->set_host(w.host);
    o->set_slots(static_cast<uint32_t>(w.slots));
    o->set_state(w.state);
    o->set_last_seen(w.last_seen);
    o->set_last_seen_ms(w.last_seen_ms);
    for (const storage::CurrentTask& t : w.tasks) {
      DashboardTask* ot = o->add_tasks();
      ot->set_task_id(static_cast<uint64_t>(t.task_id));
      ot->set_kind(t.kind);
      ot->set_object_id(static_cast<uint64_t>(t.object_id));
      ot->set_object(t.object);
      ot->set_attempt(static_cast<uint32_t>(t.attempt));
      ot->set_started_ms(t.started_ms);
    }
  }
  for (const storage::ObjectProgress& p : d.running) {
    DashboardObject* o = out->add_running();
    o->set_object_id(static_cast<uint64_t>(p.id));
    o->set_name(p.name);
    o->set_batch(p.batch);
    o->set_tasks_done(static_cast<uint64_t>(p.tasks_done));
    o->set_tasks_planned(static_cast<uint64_t>(p.tasks_planned));
    o->set_stage(p.stage);
    o->set_started_ms(p.started_ms);
  }
  out->set_running_total(static_cast<uint64_t>(d.running_total));
  for (const storage::FailedTask& f : d.dead) ToProto(f, out->add_dead());
  out->set_dead_total(static_cast<uint64_t>(d.dead_total));
  for (const storage::FailedTask& f : d.retrying) ToProto(f, out->add_retrying());
  out->set_retrying_total(static_cast<uint64_t>(d.retrying_total));
}

}  // namespace matscan::jobs
