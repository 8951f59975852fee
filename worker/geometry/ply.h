#pragma once
// Point clouds as PLY (ARCHITECTURE.md "Files"): binary little-endian, vertex
// properties x y z nx ny nz red green blue region material, one header line
// `comment material <id> <name>` per material id, and the mesh's faces. Opens
// in MeshLab and CloudCompare.

#include <array>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace matscan::geometry {

struct PlyVertex {
  float x = 0, y = 0, z = 0;
  float nx = 0, ny = 0, nz = 0;
  uint8_t red = 0, green = 0, blue = 0;
  int32_t region = 0;    // 0 = no region
  int32_t material = 0;  // 0 = unknown
};

struct PlyCloud {
  std::vector<PlyVertex> vertices;
  std::vector<std::array<uint32_t, 3>> faces;
  std::map<int32_t, std::string> materials;  // id -> name, written as comments
};

// Atomic (temporary file, then rename). Throws std::runtime_error naming the file.
void WritePly(const std::string& path, const PlyCloud& cloud);
// Reads what WritePly writes (binary little-endian with these properties).
// Throws std::runtime_error naming the file and the problem.
PlyCloud ReadPly(const std::string& path);

}  // namespace matscan::geometry
