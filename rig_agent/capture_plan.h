#pragma once
// Capture plans (proto/capture.proto): defaults, validation, and the frame
// sequence a plan implies.

#include <cstdint>
#include <string>
#include <vector>

#include "calibration.pb.h"
#include "capture.pb.h"

namespace matscan::rig {

// The number of images of OpenCV's structured_light gray-code sequence for a
// projector: 2 (ceil(log2 width) + ceil(log2 height)) - a pattern and its
// inverse per bit of the column and of the row.
int GrayCodeImageCount(int projector_width, int projector_height);

// LIGHT_SPIN table positions per revolution, at most: a tenth of a degree.
inline constexpr uint32_t kMaxFramesPerRevolution = 3600;

// The plan with every default filled in (CapturePlan's comments give them).
// Throws std::invalid_argument naming the field: angles outside [0, 360),
// a light index above 7 or planned twice, a level outside 1..1000,
// frames_per_revolution above kMaxFramesPerRevolution, a gray-code count the
// projector does not have, no projector in the calibration when structured
// light is asked for, a light-spin plan without frames.
CapturePlan CompletePlan(const CapturePlan& plan, const RigCalibration& calibration);

// One frame to take, in capture order.
struct PlannedFrame {
  uint32_t view = 0;
  double angle_deg = 0;
  CapturedFrame::Kind kind = CapturedFrame::LIGHT;
  uint32_t light = 0, level = 0, pattern = 0;
  // The frame's file name in the capture directory; also its identity.
  std::string file() const;
};

// TURNTABLE: per angle, the projector's dark, white and gray-code frames
// (lights off), then one frame per planned light (projector dark).
// LIGHT_SPIN: per table position (frames_per_revolution of them), one frame
// per planned light.
std::vector<PlannedFrame> FrameSequence(const CapturePlan& complete_plan);

}  // namespace matscan::rig
