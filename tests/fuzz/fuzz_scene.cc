// Scenes of the simulated rig (rig_agent/sim/scene.h) in the text format
// matscan-rig-sim and matscan render read: parsed, resolved against the
// repository's scenes folder (so calibration_file: "rig.txtpb" works),
// validated; then the surfaces of revolution tessellated, as the renderer
// does. The harness reads no other file: a scene naming a path with a '/'
// is skipped (that the filesystem is reachable is not the format's doing).
// Checked: a valid scene's meshes index only their own vertices.

#include "proto/message_io.h"
#include "rig_agent/sim/mesh.h"
#include "rig_agent/sim/scene.h"

using namespace matscan;

namespace {

bool PlainName(const std::string& path) { return path.find('/') == std::string::npos && path != ".."; }

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  Scene scene;
  try {
    FromText(text, &scene, "fuzz scene");
  } catch (const MessageIoError&) {
    return 0;
  }
  if (!PlainName(scene.calibration_file())) return 0;
  for (const SceneObject& o : scene.objects()) {
    for (const Part& p : o.parts()) {
      if (p.has_mesh() && !PlainName(p.mesh().ply())) return 0;
    }
  }
  Scene resolved;
  try {
    resolved = ResolveScene(scene, MATSCAN_SOURCE_DIR "/rig_agent/sim/scenes", "fuzz scene");
  } catch (const SceneError&) {
    return 0;
  }
  if (!ValidateScene(resolved).empty()) __builtin_trap();  // resolved means valid
  if (ProjectorPatternCount(resolved) < 2) __builtin_trap();
  for (const SceneObject& o : resolved.objects()) {
    for (const Part& p : o.parts()) {
      if (!p.has_revolution()) continue;
      const TriangleMesh mesh = TessellateRevolution(p.revolution());
      for (const auto& t : mesh.triangles) {
        for (uint32_t v : t) {
          if (v >= mesh.vertices.size()) __builtin_trap();
        }
      }
    }
  }
  return 0;
}
