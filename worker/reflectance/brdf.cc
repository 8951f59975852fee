#include "worker/reflectance/brdf.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace matscan {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
// A lobe whose share of the specular weight is below this is dead.
constexpr double kDeadLobeShare = 1e-9;
// A colour whose largest channel is below this contributes nothing.
constexpr double kNegligibleColor = 1e-12;

bool Finite(double v) { return std::isfinite(v); }

std::string CheckColor(const Rgb& c, const std::string& name) {
  if (!Finite(c.r()) || !Finite(c.g()) || !Finite(c.b())) return name + " is not finite";
  if (c.r() < 0 || c.g() < 0 || c.b() < 0) return name + " has a negative channel";
  return "";
}

Color FromRgb(const Rgb& c) { return {c.r(), c.g(), c.b()}; }
void SetRgb(const Color& c, Rgb* out) {
  out->set_r(c[0]);
  out->set_g(c[1]);
  out->set_b(c[2]);
}
double MaxChannel(const Color& c) { return std::max({c[0], c[1], c[2]}); }

// The largest value of cxy a + cz b over the hemisphere: (|a|, b) ranges over
// the triangle |a| + b <= 1, so the maximum sits at a vertex.
double LobePeakBase(double cxy, double cz) { return std::max({std::abs(cxy), cz, 0.0}); }

V3 Spherical(double theta, double phi) {
  return {std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi), std::cos(theta)};
}

}  // namespace

bool MakeLocalFrame(V3 normal, V3 edge, LocalFrame* frame) {
  if (!IsFinite(normal) || !IsFinite(edge)) return false;
  const double nn = Norm(normal);
  if (!(nn > 0)) return false;
  const V3 n = (1.0 / nn) * normal;
  const V3 b = Cross(n, edge);
  const double nb = Norm(b);
  if (!(nb > 1e-9 * std::max(1.0, Norm(edge)))) return false;
  frame->n = n;
  frame->b = (1.0 / nb) * b;
  frame->t = Cross(frame->b, n);
  return true;
}

V3 ToLocal(const LocalFrame& f, V3 w) { return {Dot(w, f.b), Dot(w, f.t), Dot(w, f.n)}; }

BrdfParams ToBrdf(const Signature& s, ReflectanceModel model) {
  BrdfParams p;
  p.model = model == BLEND ? BLEND : RADIOMETRIC;
  p.specular = FromRgb(s.specular_color());
  p.diffuse = FromRgb(s.diffuse_color());
  for (const Lobe& lobe : s.lobes()) p.lobes.push_back({lobe.cxy(), lobe.cz(), lobe.n()});
  p.cd = s.diffuse().cd();
  p.nd = s.diffuse().n();
  return p;
}

Signature ToSignature(const BrdfParams& p) {
  Signature s;
  SetRgb(p.specular, s.mutable_specular_color());
  SetRgb(p.diffuse, s.mutable_diffuse_color());
  for (const LobeParams& l : p.lobes) {
    Lobe* lobe = s.add_lobes();
    lobe->set_cxy(l.cxy);
    lobe->set_cz(l.cz);
    lobe->set_n(l.n);
  }
  s.mutable_diffuse()->set_cd(p.cd);
  s.mutable_diffuse()->set_n(p.nd);
  return s;
}

std::string ValidateSignature(const Signature& s) {
  if (std::string e = CheckColor(s.specular_color(), "specular_color"); !e.empty()) return e;
  if (std::string e = CheckColor(s.diffuse_color(), "diffuse_color"); !e.empty()) return e;
  if (s.lobes_size() > 3) {
    return "lobes: " + std::to_string(s.lobes_size()) + " lobes, the model has at most 3";
  }
  for (int i = 0; i < s.lobes_size(); ++i) {
    const Lobe& l = s.lobes(i);
    const std::string name = "lobes[" + std::to_string(i) + "]";
    if (!Finite(l.cxy()) || !Finite(l.cz()) || !Finite(l.n())) return name + " is not finite";
    if (!(l.n() > 0)) return name + ".n must be > 0";
    if (l.n() > 1e5) return name + ".n is above 1e5";
  }
  if (!Finite(s.diffuse().cd()) || !Finite(s.diffuse().n())) return "diffuse is not finite";
  if (s.diffuse().cd() < 0) return "diffuse.cd is negative";
  if (std::abs(s.diffuse().n()) > 100) return "diffuse.n is outside [-100, 100]";
  return "";
}

double SpecularTerm(const BrdfParams& p, double a, double b) {
  double f = 0;
  for (const LobeParams& l : p.lobes) {
    const double base = l.cxy * a + l.cz * b;
    if (base > 0) f += std::pow(base, l.n);
  }
  return f;
}

double DiffuseTerm(const BrdfParams& p, double b) {
  // b = uz vz > 0 wherever the model is evaluated; the floor keeps a negative
  // exponent finite at grazing angles.
  return p.cd * std::pow(std::max(b, 1e-6), p.nd);
}

Color PredictColor(const BrdfParams& p, V3 u, V3 v, double irradiance) {
  Color out{0, 0, 0};
  if (u.z <= 0 || v.z <= 0) return out;
  const double a = u.x * v.x + u.y * v.y;
  const double b = u.z * v.z;
  return CombineTerms(p, SpecularTerm(p, a, b), DiffuseTerm(p, b), irradiance * u.z);
}

Color CombineTerms(const BrdfParams& p, double fs, double fd, double scale) {
  Color out{0, 0, 0};
  if (p.model == BLEND) {
    const double total = fs + fd;
    if (!(total > 0)) return out;
    for (int c = 0; c < 3; ++c) out[c] = (fs * p.specular[c] + fd * p.diffuse[c]) / total;
  } else {
    for (int c = 0; c < 3; ++c) out[c] = scale * (fs * p.specular[c] + fd * p.diffuse[c]);
  }
  return out;
}

void AddObservation(V3 u, V3 v, const Color& color, double irradiance, RegionObservations* out) {
  Observation* o = out->add_observations();
  o->mutable_light()->set_x(u.x);
  o->mutable_light()->set_y(u.y);
  o->mutable_light()->set_z(u.z);
  o->mutable_view()->set_x(v.x);
  o->mutable_view()->set_y(v.y);
  o->mutable_view()->set_z(v.z);
  o->mutable_color()->set_r(color[0]);
  o->mutable_color()->set_g(color[1]);
  o->mutable_color()->set_b(color[2]);
  o->set_irradiance(irradiance);
}

Signature CanonicalSignature(const Signature& signature, ReflectanceModel model) {
  if (std::string e = ValidateSignature(signature); !e.empty()) throw std::invalid_argument(e);
  BrdfParams p = ToBrdf(signature, model);

  // Each live lobe as a direction with peak 1 and a log weight: (m C^)^n = m^n (C^)^n.
  struct Live {
    double cxy, cz, n, log_w;
  };
  std::vector<Live> live;
  for (const LobeParams& l : p.lobes) {
    const double m = LobePeakBase(l.cxy, l.cz);
    if (!(m > 0)) continue;  // never positive: zero everywhere
    const Live candidate{l.cxy / m, l.cz / m, l.n, l.n * std::log(m)};
    bool merged = false;
    for (Live& other : live) {
      if (std::abs(other.cxy - candidate.cxy) < 1e-9 && std::abs(other.cz - candidate.cz) < 1e-9 &&
          std::abs(other.n - candidate.n) < 1e-9 * candidate.n) {
        const double hi = std::max(other.log_w, candidate.log_w);
        other.log_w = hi + std::log(std::exp(other.log_w - hi) + std::exp(candidate.log_w - hi));
        merged = true;
        break;
      }
    }
    if (!merged) live.push_back(candidate);
  }
  double log_total = -std::numeric_limits<double>::infinity();
  if (!live.empty()) {
    double hi = -std::numeric_limits<double>::infinity();
    for (const Live& l : live) hi = std::max(hi, l.log_w);
    double sum = 0;
    for (const Live& l : live) sum += std::exp(l.log_w - hi);
    log_total = hi + std::log(sum);
  }

  BrdfParams out;
  out.model = p.model;
  out.specular = p.specular;
  out.diffuse = p.diffuse;
  double log_norm = log_total;  // what the lobe weights are divided by
  if (p.model == RADIOMETRIC) {
    const double scale = live.empty() ? 0.0 : std::exp(log_total);
    for (double& c : out.specular) c *= scale;
    for (double& c : out.diffuse) c *= p.cd;
    out.cd = 1;
    out.nd = p.nd;
  } else {
    // The blend form is invariant to a common scale of fs and fd: make the
    // total peak weight (lobes plus cd) one.
    const double lobes_w = live.empty() ? 0.0 : std::exp(log_total);
    const double total = lobes_w + p.cd;
    if (!(total > 0)) throw std::invalid_argument("signature reflects nothing (no lobe and diffuse.cd = 0)");
    log_norm = std::log(total);
    out.cd = p.cd / total;
    out.nd = p.nd;
  }
  for (const Color* c : {&out.specular, &out.diffuse}) {
    if (!Finite((*c)[0]) || !Finite((*c)[1]) || !Finite((*c)[2])) {
      throw std::invalid_argument("signature is out of range: its colours overflow in canonical form");
    }
  }
  const bool no_specular = live.empty() || (p.model == RADIOMETRIC && MaxChannel(out.specular) <= kNegligibleColor);
  if (!no_specular) {
    for (const Live& l : live) {
      const double share = std::exp(l.log_w - log_norm);
      if (!(share >= kDeadLobeShare)) continue;
      const double s = std::exp((l.log_w - log_norm) / l.n);
      out.lobes.push_back({l.cxy * s, l.cz * s, l.n});
    }
  }
  if (out.lobes.empty()) out.specular = {0, 0, 0};
  const bool no_diffuse = (p.model == RADIOMETRIC ? MaxChannel(out.diffuse) : out.cd) <= kNegligibleColor;
  if (no_diffuse) {
    out.diffuse = {0, 0, 0};
    out.cd = p.model == RADIOMETRIC ? 1 : 0;
    out.nd = 0;
  }
  std::sort(out.lobes.begin(), out.lobes.end(), [](const LobeParams& x, const LobeParams& y) {
    if (x.n != y.n) return x.n > y.n;
    if (x.cz != y.cz) return x.cz > y.cz;
    return x.cxy < y.cxy;
  });
  while (out.lobes.size() < 3) out.lobes.push_back({0, 0, 1});
  return ToSignature(out);
}

const std::vector<DirectionPair>& ComparisonDirections() {
  static const std::vector<DirectionPair> pairs = [] {
    std::vector<DirectionPair> out;
    // Grid: isotropy leaves only the relative azimuth.
    for (int tu = 0; tu <= 70; tu += 10) {
      for (int tv = 0; tv <= 70; tv += 10) {
        for (int dphi = 0; dphi <= 180; dphi += 30) {
          if ((tu == 0 || tv == 0) && dphi > 0) continue;  // azimuth is meaningless at the pole
          out.push_back({Spherical(tu * kDeg, 0), Spherical(tv * kDeg, dphi * kDeg)});
        }
      }
    }
    // Around the mirror direction, where sharp lobes live.
    for (int t = 5; t <= 65; t += 10) {
      for (double off : {0.0, 0.5, 1.0, 2.0, 4.0, 8.0}) {
        out.push_back({Spherical(t * kDeg, 0), Spherical((t + off) * kDeg, kPi)});
        if (off > 0) {
          const double dphi = off * kDeg / std::sin(t * kDeg);
          out.push_back({Spherical(t * kDeg, 0), Spherical(t * kDeg, kPi - dphi)});
        }
      }
    }
    return out;
  }();
  return pairs;
}

std::vector<double> ResponseTable(const BrdfParams& brdf) {
  const auto& pairs = ComparisonDirections();
  std::vector<double> table;
  table.reserve(pairs.size() * 3);
  for (const DirectionPair& pair : pairs) {
    const Color c = PredictColor(brdf, pair.u, pair.v, 1.0);
    table.insert(table.end(), c.begin(), c.end());
  }
  return table;
}

double BrdfDistance(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size() || a.empty()) throw std::invalid_argument("response tables differ in size");
  double sum = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const double d = std::log(kBrdfLogFloor + std::max(a[i], 0.0)) -
                     std::log(kBrdfLogFloor + std::max(b[i], 0.0));
    sum += d * d;
  }
  return std::sqrt(sum / static_cast<double>(a.size()));
}

double RelativeBrdfRmse(const std::vector<double>& reference, const std::vector<double>& other) {
  if (reference.size() != other.size() || reference.empty()) {
    throw std::invalid_argument("response tables differ in size");
  }
  double diff = 0, signal = 0;
  for (size_t i = 0; i < reference.size(); ++i) {
    diff += (reference[i] - other[i]) * (reference[i] - other[i]);
    signal += reference[i] * reference[i];
  }
  if (!(signal > 0)) return diff > 0 ? std::numeric_limits<double>::infinity() : 0.0;
  return std::sqrt(diff / signal);
}

double ParameterDistance(const Signature& a, const Signature& b) {
  std::vector<double> va, vb;
  auto flatten = [](const Signature& s, std::vector<double>* v) {
    for (const Rgb* c : {&s.specular_color(), &s.diffuse_color()}) {
      for (double x : {c->r(), c->g(), c->b()}) v->push_back(std::log(kBrdfLogFloor + x));
    }
    for (int i = 0; i < 3; ++i) {
      const Lobe l = i < s.lobes_size() ? s.lobes(i) : Lobe();
      v->push_back(l.cxy());
      v->push_back(l.cz());
      v->push_back(0.25 * std::log(std::max(l.n(), 1e-9)));
    }
    v->push_back(s.diffuse().cd());
    v->push_back(s.diffuse().n());
  };
  flatten(a, &va);
  flatten(b, &vb);
  double sum = 0;
  for (size_t i = 0; i < va.size(); ++i) sum += (va[i] - vb[i]) * (va[i] - vb[i]);
  return std::sqrt(sum / static_cast<double>(va.size()));
}

}  // namespace matscan
