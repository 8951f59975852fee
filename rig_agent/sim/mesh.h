#pragma once
// Triangle meshes for the simulated rig's scenes: PLY files (read and write)
// and surfaces of revolution tessellated from a profile.

#include <array>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "scene.pb.h"
#include "worker/reflectance/vec3.h"

namespace matscan {

struct TriangleMesh {
  std::vector<V3> vertices;
  // Per-vertex unit normals, parallel to `vertices`; empty when the file had none.
  std::vector<V3> normals;
  std::vector<std::array<uint32_t, 3>> triangles;
};

class MeshError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Reads an ascii or binary_little_endian PLY: element vertex with float or
// double x y z (and optionally nx ny nz), element face with a list
// vertex_indices (polygons are fanned into triangles); other elements and
// properties are skipped. Throws MeshError "path: what" on a malformed file,
// an index out of range, no triangles, or non-finite coordinates.
TriangleMesh ReadPly(const std::string& path);

// Writes a PLY (binary little endian unless `ascii`), normals when present.
// Throws MeshError.
void WritePly(const std::string& path, const TriangleMesh& mesh, bool ascii = false);

// Fills `normals` with area-weighted vertex normals (replacing any).
void ComputeVertexNormals(TriangleMesh* mesh);

// The most vertices a surface of revolution may have (its profile points,
// densified, times its segments).
inline constexpr uint64_t kMaxRevolutionVertices = uint64_t{1} << 20;

// Empty when `revolution` can be tessellated; else one line naming the field.
std::string ValidateRevolution(const Revolution& revolution);
// The surface of revolution as a closed-where-the-profile-meets-the-axis
// mesh with smooth vertex normals. Precondition: ValidateRevolution is empty.
TriangleMesh TessellateRevolution(const Revolution& revolution);

}  // namespace matscan
