#include "worker/geometry/ply.h"

#include <cstring>
#include <sstream>
#include <stdexcept>

#include "proto/message_io.h"

namespace matscan::geometry {
namespace {

template <typename T>
void Put(std::string* out, T v) {
  char bytes[sizeof(T)];
  std::memcpy(bytes, &v, sizeof(T));  // the machines are little-endian (x86-64)
  out->append(bytes, sizeof(T));
}

template <typename T>
T Get(const std::string& in, size_t* at, const std::string& path) {
  if (*at + sizeof(T) > in.size()) throw std::runtime_error(path + ": PLY data is truncated");
  T v;
  std::memcpy(&v, in.data() + *at, sizeof(T));
  *at += sizeof(T);
  return v;
}

const char* kVertexProperties =
    "property float x\nproperty float y\nproperty float z\n"
    "property float nx\nproperty float ny\nproperty float nz\n"
    "property uchar red\nproperty uchar green\nproperty uchar blue\n"
    "property int region\nproperty int material\n";

}  // namespace

void WritePly(const std::string& path, const PlyCloud& cloud) {
  std::ostringstream header;
  header << "ply\nformat binary_little_endian 1.0\ncomment matscan point cloud\n";
  for (const auto& [id, name] : cloud.materials) {
    if (name.find('\n') != std::string::npos) throw std::runtime_error(path + ": material name with a newline");
    header << "comment material " << id << " " << name << "\n";
  }
  header << "element vertex " << cloud.vertices.size() << "\n" << kVertexProperties;
  header << "element face " << cloud.faces.size() << "\nproperty list uchar int vertex_indices\nend_header\n";
  std::string data = header.str();
  data.reserve(data.size() + cloud.vertices.size() * 35 + cloud.faces.size() * 13);
  for (const PlyVertex& v : cloud.vertices) {
    for (float f : {v.x, v.y, v.z, v.nx, v.ny, v.nz}) Put(&data, f);
    Put(&data, v.red);
    Put(&data, v.green);
    Put(&data, v.blue);
    Put(&data, v.region);
    Put(&data, v.material);
  }
  for (const auto& f : cloud.faces) {
    Put<uint8_t>(&data, 3);
    for (uint32_t i : f) {
      if (i >= cloud.vertices.size()) throw std::runtime_error(path + ": a face refers to a missing vertex");
      Put<int32_t>(&data, static_cast<int32_t>(i));
    }
  }
  try {
    WriteStringToFileAtomic(path, data);
  } catch (const MessageIoError& e) {
    throw std::runtime_error(e.what());
  }
}

PlyCloud ReadPly(const std::string& path) {
  std::string in;
  try {
    in = ReadFileToString(path);
  } catch (const MessageIoError& e) {
    throw std::runtime_error(e.what());
  }
  const size_t end = in.find("end_header\n");
  if (in.compare(0, 4, "ply\n") != 0 || end == std::string::npos) throw std::runtime_error(path + ": not a PLY file");
  std::istringstream header(in.substr(0, end));
  PlyCloud cloud;
  size_t vertices = 0, faces = 0;
  std::string line, properties;
  bool binary = false;
  while (std::getline(header, line)) {
    std::istringstream words(line);
    std::string word;
    words >> word;
    if (word == "format") {
      std::string format;
      words >> format;
      binary = format == "binary_little_endian";
    } else if (word == "comment") {
      std::string kind;
      int32_t id;
      if (words >> kind && kind == "material" && words >> id) {
        std::string name;
        std::getline(words >> std::ws, name);
        cloud.materials[id] = name;
      }
    } else if (word == "element") {
      std::string kind;
      size_t count;
      words >> kind >> count;
      (kind == "vertex" ? vertices : faces) = count;
    } else if (word == "property" && faces == 0) {
      properties += line + "\n";
    }
  }
  if (!binary) throw std::runtime_error(path + ": only binary_little_endian PLY is read");
  if (properties != kVertexProperties) throw std::runtime_error(path + ": vertex properties are not matscan's");
  size_t at = end + 11;
  cloud.vertices.resize(vertices);
  for (PlyVertex& v : cloud.vertices) {
    for (float* f : {&v.x, &v.y, &v.z, &v.nx, &v.ny, &v.nz}) *f = Get<float>(in, &at, path);
    v.red = Get<uint8_t>(in, &at, path);
    v.green = Get<uint8_t>(in, &at, path);
    v.blue = Get<uint8_t>(in, &at, path);
    v.region = Get<int32_t>(in, &at, path);
    v.material = Get<int32_t>(in, &at, path);
  }
  cloud.faces.resize(faces);
  for (auto& f : cloud.faces) {
    if (Get<uint8_t>(in, &at, path) != 3) throw std::runtime_error(path + ": a face is not a triangle");
    for (uint32_t& i : f) i = static_cast<uint32_t>(Get<int32_t>(in, &at, path));
  }
  return cloud;
}

}  // namespace matscan::geometry
