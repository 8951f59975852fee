#include "rig_agent/sim/mesh.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>

namespace matscan {
namespace {

constexpr double kPi = 3.14159265358979323846;
// Bounds that keep a corrupt header from allocating the machine away.
constexpr uint64_t kMaxVertices = 20'000'000;
constexpr uint64_t kMaxFaces = 40'000'000;

enum class PlyType { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

bool ParsePlyType(const std::string& s, PlyType* t) {
  static const std::pair<const char*, PlyType> kNames[] = {
      {"char", PlyType::kInt8},     {"int8", PlyType::kInt8},      {"uchar", PlyType::kUint8},
      {"uint8", PlyType::kUint8},   {"short", PlyType::kInt16},    {"int16", PlyType::kInt16},
      {"ushort", PlyType::kUint16}, {"uint16", PlyType::kUint16},  {"int", PlyType::kInt32},
      {"int32", PlyType::kInt32},   {"uint", PlyType::kUint32},    {"uint32", PlyType::kUint32},
      {"float", PlyType::kFloat32}, {"float32", PlyType::kFloat32}, {"double", PlyType::kFloat64},
      {"float64", PlyType::kFloat64}};
  for (const auto& [name, type] : kNames) {
    if (s == name) {
      *t = type;
      return true;
    }
  }
  return false;
}

size_t TypeSize(PlyType t) {
  switch (t) {
    case PlyType::kInt8:
    case PlyType::kUint8:
      return 1;
    case PlyType::kInt16:
    case PlyType::kUint16:
      return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32:
      return 4;
    case PlyType::kFloat64:
      return 8;
  }
  return 1;
}

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::kFloat32;
  bool is_list = false;
  PlyType count_type = PlyType::kUint8;
};

struct PlyElement {
  std::string name;
  uint64_t count = 0;
  std::vector<PlyProperty> properties;
};

// Reads values of either encoding from the body; every read is bounds checked.
class PlyBody {
 public:
  PlyBody(const std::string& data, size_t offset, bool ascii, const std::string& path)
      : data_(data), pos_(offset), ascii_(ascii), path_(path) {}

  double Read(PlyType t) {
    if (ascii_) return ReadAscii();
    const size_t n = TypeSize(t);
    if (pos_ + n > data_.size()) throw MeshError(path_ + ": truncated binary body");
    const char* p = data_.data() + pos_;
    pos_ += n;
    switch (t) {
      case PlyType::kInt8: {
        int8_t v;
        std::memcpy(&v, p, 1);
        return v;
      }
      case PlyType::kUint8: {
        uint8_t v;
        std::memcpy(&v, p, 1);
        return v;
      }
      case PlyType::kInt16: {
        int16_t v;
        std::memcpy(&v, p, 2);
        return v;
      }
      case PlyType::kUint16: {
        uint16_t v;
        std::memcpy(&v, p, 2);
        return v;
      }
      case PlyType::kInt32: {
        int32_t v;
        std::memcpy(&v, p, 4);
        return v;
      }
      case PlyType::kUint32: {
        uint32_t v;
        std::memcpy(&v, p, 4);
        return v;
      }
      case PlyType::kFloat32: {
        float v;
        std::memcpy(&v, p, 4);
        return v;
      }
      case PlyType::kFloat64: {
        double v;
        std::memcpy(&v, p, 8);
        return v;
      }
    }
    return 0;
  }

  size_t remaining() const { return data_.size() - pos_; }

 private:
  double ReadAscii() {
    while (pos_ < data_.size() && std::isspace(static_cast<unsigned char>(data_[pos_]))) ++pos_;
    if (pos_ >= data_.size()) throw MeshError(path_ + ": truncated ascii body");
    const char* begin = data_.c_str() + pos_;
    char* end = nullptr;
    const double v = std::strtod(begin, &end);
    if (end == begin) throw MeshError(path_ + ": bad number in ascii body near byte " + std::to_string(pos_));
    pos_ += static_cast<size_t>(end - begin);
    return v;
  }

  const std::string& data_;
  size_t pos_;
  bool ascii_;
  const std::string& path_;
};

}  // namespace

TriangleMesh ReadPly(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw MeshError(path + ": cannot open");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  const std::string data = buffer.str();

  // Header: lines up to "end_header".
  size_t pos = 0;
  auto next_line = [&](std::string* line) {
    if (pos >= data.size()) return false;
    size_t end = data.find('\n', pos);
    if (end == std::string::npos) end = data.size();
    *line = data.substr(pos, end - pos);
    if (!line->empty() && line->back() == '\r') line->pop_back();
    pos = end + 1;
    return true;
  };
  std::string line;
  if (!next_line(&line) || line != "ply") throw MeshError(path + ": not a PLY file (no 'ply' magic)");
  bool ascii = false, have_format = false, ended = false;
  std::vector<PlyElement> elements;
  while (next_line(&line)) {
    std::istringstream words(line);
    std::string keyword;
    words >> keyword;
    if (keyword.empty() || keyword == "comment" || keyword == "obj_info") continue;
    if (keyword == "end_header") {
      ended = true;
      break;
    }
    if (keyword == "format") {
      std::string format;
      words >> format;
      if (format == "ascii") {
        ascii = true;
      } else if (format != "binary_little_endian") {
        throw MeshError(path + ": unsupported PLY format '" + format + "'");
      }
      have_format = true;
    } else if (keyword == "element") {
      PlyElement e;
      long long count = -1;
      words >> e.name >> count;
      if (e.name.empty() || count < 0) throw MeshError(path + ": bad element line '" + line + "'");
      e.count = static_cast<uint64_t>(count);
      elements.push_back(e);
    } else if (keyword == "property") {
      if (elements.empty()) throw MeshError(path + ": property before any element");
      PlyProperty p;
      std::string type;
      words >> type;
      if (type == "list") {
        std::string count_type, item_type;
        words >> count_type >> item_type >> p.name;
        p.is_list = true;
        if (!ParsePlyType(count_type, &p.count_type) || !ParsePlyType(item_type, &p.type)) {
          throw MeshError(path + ": bad list property '" + line + "'");
        }
      } else {
        words >> p.name;
        if (!ParsePlyType(type, &p.type)) throw MeshError(path + ": unknown property type '" + type + "'");
      }
      if (p.name.empty()) throw MeshError(path + ": property without a name");
      elements.back().properties.push_back(p);
    } else {
      throw MeshError(path + ": unknown header line '" + line + "'");
    }
  }
  if (!ended) throw MeshError(path + ": no end_header");
  if (!have_format) throw MeshError(path + ": no format line");

  TriangleMesh mesh;
  PlyBody body(data, pos, ascii, path);
  bool have_vertices = false;
  for (const PlyElement& e : elements) {
    if (e.name == "vertex") {
      if (e.count > kMaxVertices) throw MeshError(path + ": too many vertices");
      int ix = -1, iy = -1, iz = -1, inx = -1, iny = -1, inz = -1;
      for (size_t i = 0; i < e.properties.size(); ++i) {
        const std::string& n = e.properties[i].name;
        const int k = static_cast<int>(i);
        if (n == "x") ix = k;
        if (n == "y") iy = k;
        if (n == "z") iz = k;
        if (n == "nx") inx = k;
        if (n == "ny") iny = k;
        if (n == "nz") inz = k;
      }
      if (ix < 0 || iy < 0 || iz < 0) throw MeshError(path + ": vertex element lacks x, y or z");
      const bool normals = inx >= 0 && iny >= 0 && inz >= 0;
      // A binary body must hold at least the fixed-size part of every vertex.
      if (!ascii && e.count > body.remaining()) throw MeshError(path + ": truncated binary body");
      mesh.vertices.resize(e.count);
      if (normals) mesh.normals.resize(e.count);
      std::vector<double> values(e.properties.size());
      for (uint64_t v = 0; v < e.count; ++v) {
        for (size_t i = 0; i < e.properties.size(); ++i) {
          const PlyProperty& p = e.properties[i];
          if (p.is_list) {
            const double n = body.Read(p.count_type);
            if (n < 0 || n > 1000) throw MeshError(path + ": bad list length in vertex element");
            for (int j = 0; j < static_cast<int>(n); ++j) body.Read(p.type);
            values[i] = 0;
          } else {
            values[i] = body.Read(p.type);
          }
        }
        mesh.vertices[v] = {values[ix], values[iy], values[iz]};
        if (!IsFinite(mesh.vertices[v])) {
          throw MeshError(path + ": vertex " + std::to_string(v) + " is not finite");
        }
        if (normals) {
          const V3 n = {values[inx], values[iny], values[inz]};
          mesh.normals[v] = IsFinite(n) && Norm(n) > 0 ? Normalized(n) : V3{0, 0, 0};
        }
      }
      have_vertices = true;
    } else if (e.name == "face") {
      if (e.count > kMaxFaces) throw MeshError(path + ": too many faces");
      if (!have_vertices) throw MeshError(path + ": face element before the vertex element");
      for (uint64_t f = 0; f < e.count; ++f) {
        for (const PlyProperty& p : e.properties) {
          if (!p.is_list) {
            body.Read(p.type);
            continue;
          }
          const double count = body.Read(p.count_type);
          if (count < 0 || count > 1000 || count != std::floor(count)) {
            throw MeshError(path + ": face " + std::to_string(f) + " has a bad vertex count");
          }
          std::vector<uint32_t> ids(static_cast<size_t>(count));
          for (auto& id : ids) {
            const double v = body.Read(p.type);
            if (v < 0 || v >= static_cast<double>(mesh.vertices.size()) || v != std::floor(v)) {
              throw MeshError(path + ": face " + std::to_string(f) + " indexes a vertex out of range");
            }
            id = static_cast<uint32_t>(v);
          }
          if (p.name != "vertex_indices" && p.name != "vertex_index") continue;
          for (size_t k = 2; k < ids.size(); ++k) mesh.triangles.push_back({ids[0], ids[k - 1], ids[k]});
        }
      }
    } else {
      // Skip an element we do not use, property by property.
      if (e.count > kMaxFaces) throw MeshError(path + ": element '" + e.name + "' is too large");
      for (uint64_t r = 0; r < e.count; ++r) {
        for (const PlyProperty& p : e.properties) {
          if (p.is_list) {
            const double n = body.Read(p.count_type);
            if (n < 0 || n > 100000) throw MeshError(path + ": bad list length");
            for (int j = 0; j < static_cast<int>(n); ++j) body.Read(p.type);
          } else {
            body.Read(p.type);
          }
        }
      }
    }
  }
  if (mesh.triangles.empty()) throw MeshError(path + ": no triangles");
  if (mesh.normals.empty()) ComputeVertexNormals(&mesh);
  return mesh;
}

void WritePly(const std::string& path, const TriangleMesh& mesh, bool ascii) {
  const bool normals = mesh.normals.size() == mesh.vertices.size() && !mesh.normals.empty();
  std::ostringstream out;
  out << "ply\nformat " << (ascii ? "ascii" : "binary_little_endian") << " 1.0\n"
      << "comment matscan mesh\nelement vertex " << mesh.vertices.size() << "\n"
      << "property float x\nproperty float y\nproperty float z\n";
  if (normals) out << "property float nx\nproperty float ny\nproperty float nz\n";
  out << "element face " << mesh.triangles.size() << "\nproperty list uchar uint vertex_indices\nend_header\n";
  auto put_float = [&](double v) {
    if (ascii) {
      out << v << ' ';
    } else {
      const float f = static_cast<float>(v);
      out.write(reinterpret_cast<const char*>(&f), 4);
    }
  };
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    put_float(mesh.vertices[i].x);
    put_float(mesh.vertices[i].y);
    put_float(mesh.vertices[i].z);
    if (normals) {
      put_float(mesh.normals[i].x);
      put_float(mesh.normals[i].y);
      put_float(mesh.normals[i].z);
    }
    if (ascii) out << '\n';
  }
  for (const auto& t : mesh.triangles) {
    if (ascii) {
      out << "3 " << t[0] << ' ' << t[1] << ' ' << t[2] << '\n';
    } else {
      const uint8_t three = 3;
      out.write(reinterpret_cast<const char*>(&three), 1);
      out.write(reinterpret_cast<const char*>(t.data()), 12);
    }
  }
  std::ofstream file(path, std::ios::binary | std::ios::trunc);
  const std::string s = out.str();
  file.write(s.data(), static_cast<std::streamsize>(s.size()));
  if (!file) throw MeshError(path + ": write failed");
}

void ComputeVertexNormals(TriangleMesh* mesh) {
  std::vector<V3> sum(mesh->vertices.size());
  for (const auto& t : mesh->triangles) {
    const V3 a = mesh->vertices[t[0]], b = mesh->vertices[t[1]], c = mesh->vertices[t[2]];
    const V3 n = Cross(b - a, c - a);  // length = twice the area: area weighting
    for (uint32_t k : t) sum[k] = sum[k] + n;
  }
  mesh->normals.resize(mesh->vertices.size());
  for (size_t i = 0; i < sum.size(); ++i) {
    const double len = Norm(sum[i]);
    mesh->normals[i] = len > 0 ? (1.0 / len) * sum[i] : V3{0, 0, 0};
  }
}

std::string ValidateRevolution(const Revolution& r) {
  if (r.profile_size() < 2) return "profile needs at least 2 points";
  for (int i = 0; i < r.profile_size(); ++i) {
    const ProfilePoint& p = r.profile(i);
    if (!std::isfinite(p.r()) || !std::isfinite(p.z())) return "profile[" + std::to_string(i) + "] is not finite";
    if (p.r() < 0) return "profile[" + std::to_string(i) + "].r is negative";
  }
  if (r.segments() != 0 && (r.segments() < 3 || r.segments() > 4096)) return "segments must be in 3..4096";
  if (r.subdivisions() > 64) return "subdivisions must be at most 64";
  if (r.ribs() > 64) return "ribs must be at most 64";
  if (!(r.rib_depth() >= 0 && r.rib_depth() <= 0.9)) return "rib_depth must be in 0..0.9";
  if (!(r.rib_sharpness() >= 0 && r.rib_sharpness() <= 100)) return "rib_sharpness must be in 0..100";
  // Each limit above allows a mesh a few kilobytes of scene would make
  // gigabytes of: bound their product, the vertices TessellateRevolution makes.
  const uint64_t sub = r.subdivisions() == 0 ? 4 : r.subdivisions();
  const uint64_t segments = r.segments() == 0 ? 96 : r.segments();
  const uint64_t vertices = ((static_cast<uint64_t>(r.profile_size()) - 1) * sub + 1) * segments;
  if (vertices > kMaxRevolutionVertices) {
    return "(profile points - 1) x subdivisions x segments makes " + std::to_string(vertices) +
           " vertices, more than " + std::to_string(kMaxRevolutionVertices);
  }
  return "";
}

TriangleMesh TessellateRevolution(const Revolution& rev) {
  // The profile, densified with a Catmull-Rom spline through the points so a
  // few points give a smooth outline.
  const int sub = rev.subdivisions() == 0 ? 4 : static_cast<int>(rev.subdivisions());
  const int n = rev.profile_size();
  auto point = [&](int i) {
    i = std::clamp(i, 0, n - 1);
    return std::array<double, 2>{rev.profile(i).r(), rev.profile(i).z()};
  };
  std::vector<std::array<double, 2>> profile;
  for (int i = 0; i + 1 < n; ++i) {
    const auto p0 = point(i - 1), p1 = point(i), p2 = point(i + 1), p3 = point(i + 2);
    for (int s = 0; s < sub; ++s) {
      const double t = static_cast<double>(s) / sub, t2 = t * t, t3 = t2 * t;
      std::array<double, 2> q;
      for (int k = 0; k < 2; ++k) {
        q[k] = 0.5 * (2 * p1[k] + (-p0[k] + p2[k]) * t + (2 * p0[k] - 5 * p1[k] + 4 * p2[k] - p3[k]) * t2 +
                      (-p0[k] + 3 * p1[k] - 3 * p2[k] + p3[k]) * t3);
      }
      // No overshoot past the segment's ends (a corner stays a corner, r
      // never crosses the axis); the end points stay exact.
      for (int k = 0; k < 2; ++k) q[k] = std::clamp(q[k], std::min(p1[k], p2[k]), std::max(p1[k], p2[k]));
      if (s == 0) q = p1;
      profile.push_back(q);
    }
  }
  profile.push_back(point(n - 1));

  const int segments = rev.segments() == 0 ? 96 : static_cast<int>(rev.segments());
  const double sharp = rev.rib_sharpness() == 0 ? 1.0 : rev.rib_sharpness();
  std::vector<double> factor(segments, 1.0);
  for (int j = 0; j < segments; ++j) {
    const double phi = 2 * kPi * j / segments;
    if (rev.ribs() > 0) {
      const double c = std::abs(std::cos(rev.ribs() * phi / 2));
      factor[j] = 1 - rev.rib_depth() * (1 - std::pow(c, sharp));
    }
  }

  TriangleMesh mesh;
  // ring[i]: index of the first vertex of profile point i; a point on the
  // axis is a single pole vertex.
  std::vector<int> ring(profile.size());
  std::vector<bool> pole(profile.size());
  for (size_t i = 0; i < profile.size(); ++i) {
    ring[i] = static_cast<int>(mesh.vertices.size());
    const double r = profile[i][0], z = profile[i][1];
    pole[i] = r < 1e-12;
    if (pole[i]) {
      mesh.vertices.push_back({0, 0, z});
      continue;
    }
    for (int j = 0; j < segments; ++j) {
      const double phi = 2 * kPi * j / segments;
      const double rr = r * factor[j];
      mesh.vertices.push_back({rr * std::cos(phi), rr * std::sin(phi), z});
    }
  }
  auto vid = [&](size_t i, int j) {
    return static_cast<uint32_t>(pole[i] ? ring[i] : ring[i] + (j % segments));
  };
  for (size_t i = 0; i + 1 < profile.size(); ++i) {
    if (pole[i] && pole[i + 1]) continue;
    for (int j = 0; j < segments; ++j) {
      const uint32_t a = vid(i, j), b = vid(i, j + 1), c = vid(i + 1, j), d = vid(i + 1, j + 1);
      if (!pole[i]) mesh.triangles.push_back({a, b, c});
      if (!pole[i + 1]) mesh.triangles.push_back({b, d, c});
    }
  }
  ComputeVertexNormals(&mesh);
  return mesh;
}

}  // namespace matscan
