// Capture plans (rig_agent/capture_plan.h) as the agent reads them: text
// format, then CompletePlan against the rig's calibration (the repository's
// rig.txtpb) and the frame sequence. Checked: a completed plan's sequence has
// the size its fields imply, every frame's file name is unique.

#include <set>

#include "proto/message_io.h"
#include "rig_agent/capture_plan.h"

using namespace matscan;

namespace {

const RigCalibration& Calibration() {
  static const RigCalibration cal = [] {
    RigCalibration c;
    ReadMessage(MATSCAN_SOURCE_DIR "/rig_agent/sim/scenes/rig.txtpb", &c);
    return c;
  }();
  return cal;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  CapturePlan plan;
  try {
    FromText(text, &plan, "fuzz plan");
  } catch (const MessageIoError&) {
    return 0;
  }
  for (const RigCalibration* cal : {&Calibration(), &RigCalibration::default_instance()}) {
    CapturePlan complete;
    try {
      complete = rig::CompletePlan(plan, *cal);
    } catch (const std::invalid_argument&) {
      continue;
    }
    const std::vector<rig::PlannedFrame> frames = rig::FrameSequence(complete);
    size_t per_view = static_cast<size_t>(complete.lights_size());
    if (complete.mode() != LIGHT_SPIN && !complete.skip_structured_light())
      per_view += 2 + complete.gray_code_images();
    if (frames.size() != per_view * static_cast<size_t>(complete.angles_deg_size())) __builtin_trap();
    std::set<std::string> names;
    for (const rig::PlannedFrame& f : frames) {
      // The file name is the frame's identity in the spool: a repeat is a
      // frame the agent would skip as already taken.
      if (!names.insert(f.file()).second) __builtin_trap();
    }
  }
  return 0;
}
