#pragma once
// The truth of a capture Dataset's points, from the renderer: what material
// each point of a simulated capture really is. For judging an analysis
// (matscan evaluate, the analysis benchmark); it never feeds one.

#include <string>
#include <vector>

#include "dataset.pb.h"

namespace matscan {

// Renders every view's material ids (noise-free truth maps) of the scene at
// `scene_path` at the Dataset's turntable angles and camera size; a point's
// true material is the one most of the pixels it maps to show ("" when it
// maps to none or only to background). Throws std::runtime_error naming the
// scene when it cannot be loaded.
std::vector<std::string> MaterialTruthOfPoints(const Dataset& dataset, const std::string& scene_path);

// The same for the parts: "object/part" (Renderer::PartNames) per point.
std::vector<std::string> PartTruthOfPoints(const Dataset& dataset, const std::string& scene_path);

}  // namespace matscan
