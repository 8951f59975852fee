#include "worker/geometry/structured_light.h"

#include <opencv2/core.hpp>
#include <opencv2/structured_light.hpp>

#include <Eigen/LU>
#include <cmath>
#include <stdexcept>
#include <vector>

namespace matscan::geometry {
namespace {

// 8-bit grey, as OpenCV's decoder reads its images.
cv::Mat Grey8(const image::Image& im) {
  // grey = round(255 (r + g + b) / (3 max)) in integers: round half up is
  // exact here (2 * 255 * sum is even, 3 * max odd, so no sum lands on a
  // half), and it spares a floating-point lround per pixel.
  cv::Mat m(im.height, im.width, CV_8U);
  const uint64_t den = 3 * static_cast<uint64_t>(im.max_value());
  const bool eight_bit = im.max_value() == 255;
  for (int y = 0; y < im.height; ++y) {
    uint8_t* row = m.ptr<uint8_t>(y);
    const uint16_t* src = &im.rgb[3 * static_cast<size_t>(y) * im.width];
    if (eight_bit) {  // round(sum / 3) = (sum + 1) / 3
      for (int x = 0; x < im.width; ++x) {
        row[x] = static_cast<uint8_t>((uint32_t{src[3 * x]} + src[3 * x + 1] + src[3 * x + 2] + 1) / 3);
      }
    } else {
      for (int x = 0; x < im.width; ++x) {
        const uint64_t sum = uint64_t{src[3 * x]} + src[3 * x + 1] + src[3 * x + 2];
        row[x] = static_cast<uint8_t>((2 * 255 * sum + den) / (2 * den));
      }
    }
  }
  return m;
}

cv::Ptr<cv::structured_light::GrayCodePattern> MakePattern(int w, int h) {
  cv::structured_light::GrayCodePattern::Params params;
  params.width = w;
  params.height = h;
  return cv::structured_light::GrayCodePattern::create(params);
}

}  // namespace

std::string DecodeOptions::Check() const {
  if (!(min_white_dark > 0 && min_white_dark < 1)) return "min_white_dark must be in (0, 1)";
  if (!(min_bit_contrast >= 0 && min_bit_contrast < 1)) return "min_bit_contrast must be in [0, 1)";
  return "";
}

std::string TriangulationOptions::Check() const {
  if (!(max_ray_gap > 0)) return "max_ray_gap must be > 0";
  if (min_camera_pixels < 1) return "min_camera_pixels must be >= 1";
  if (subpixel_window < 0 || subpixel_window > 5) return "subpixel_window must be in 0..5";
  return "";
}

size_t Correspondences::decoded() const {
  size_t n = 0;
  for (int32_t p : projector_pixel) n += p >= 0;
  return n;
}

int GrayCodeImageCount(int w, int h) {
  if (w < 2 || h < 2) throw std::invalid_argument("projector size must be at least 2 x 2");
  return static_cast<int>(MakePattern(w, h)->getNumberOfPatternImages());
}

Correspondences DecodeGrayCode(const std::vector<const image::Image*>& patterns, const image::Image& white,
                               const image::Image& dark, int pw, int ph, const DecodeOptions& options) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("decode options: " + e);
  const int expected = GrayCodeImageCount(pw, ph);
  if (static_cast<int>(patterns.size()) != expected) {
    throw std::invalid_argument("gray code: " + std::to_string(patterns.size()) + " pattern frames, a " +
                                std::to_string(pw) + "x" + std::to_string(ph) + " projector needs " +
                                std::to_string(expected));
  }
  const int w = white.width, h = white.height;
  auto same_size = [&](const image::Image& im, const std::string& what) {
    if (im.width != w || im.height != h) {
      throw std::invalid_argument("gray code: " + what + " is " + std::to_string(im.width) + "x" +
                                  std::to_string(im.height) + ", the white frame " + std::to_string(w) +
                                  "x" + std::to_string(h));
    }
  };
  same_size(dark, "the dark frame");
  std::vector<cv::Mat> grey;
  grey.reserve(patterns.size());
  for (size_t i = 0; i < patterns.size(); ++i) {
    if (!patterns[i]) throw std::invalid_argument("gray code: pattern frame " + std::to_string(i) + " is missing");
    same_size(*patterns[i], "pattern frame " + std::to_string(i));
    grey.push_back(Grey8(*patterns[i]));
  }
  const cv::Mat white8 = Grey8(white), dark8 = Grey8(dark);
  auto pattern = MakePattern(pw, ph);
  pattern->setWhiteThreshold(static_cast<size_t>(std::lround(options.min_bit_contrast * 255)));
  const int min_white_dark = static_cast<int>(std::lround(options.min_white_dark * 255));

  Correspondences out;
  out.width = w;
  out.height = h;
  out.projector_width = pw;
  out.projector_height = ph;
  out.projector_pixel.assign(static_cast<size_t>(w) * h, -1);
  for (int y = 0; y < h; ++y) {
    const uint8_t* wr = white8.ptr<uint8_t>(y);
    const uint8_t* dr = dark8.ptr<uint8_t>(y);
    for (int x = 0; x < w; ++x) {
      if (wr[x] - dr[x] < min_white_dark) continue;  // not lit by the projector: shadow
      cv::Point proj;
      if (pattern->getProjPixel(grey, x, y, proj)) continue;  // true means error
      if (proj.x < 0 || proj.x >= pw || proj.y < 0 || proj.y >= ph) continue;
      out.projector_pixel[static_cast<size_t>(y) * w + x] = proj.y * pw + proj.x;
    }
  }
  return out;
}

std::vector<ViewPoint> Triangulate(const Correspondences& c, const PinholeDevice& camera,
                                   const PinholeDevice& projector, const TriangulationOptions& options) {
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("triangulation options: " + e);
  struct Sum {
    int32_t p = -1;  // the projector pixel
    double x = 0, y = 0;
    int n = 0;
  };
  // The projector pixels in order of first appearance, and where each one's
  // sum is (a dense index over the projector: the neighbour look-ups below).
  const int pw = c.projector_width, ph = c.projector_height;
  std::vector<Sum> sums;
  std::vector<int32_t> slot(static_cast<size_t>(pw) * ph, -1);
  for (int y = 0; y < c.height; ++y) {
    for (int x = 0; x < c.width; ++x) {
      const int32_t p = c.projector_pixel[static_cast<size_t>(y) * c.width + x];
      if (p < 0 || p >= pw * ph) continue;
      int32_t& k = slot[static_cast<size_t>(p)];
      if (k < 0) {
        k = static_cast<int32_t>(sums.size());
        sums.push_back({p, 0, 0, 0});
      }
      Sum& s = sums[static_cast<size_t>(k)];
      s.x += x;
      s.y += y;
      ++s.n;
    }
  }
  // The camera position of a projector pixel's centre. Its own camera pixels'
  // centroid is quantised: a projector pixel covers only a few camera pixels
  // (about 2 on the standard rig), and which ones fall inside it moves the
  // centroid by a quarter pixel or more, which the triangulation turns into
  // depth noise of a third of the point spacing (most of the normals' error
  // on flat faces). The projector -> camera map is smooth on a surface, so
  // fit it as affine over the projector pixel's neighbourhood (centroids
  // weighted by their pixel counts) and take the fit at its centre: the
  // quantisation averages out over the window's ~9x more camera pixels.
  // Neighbours across a depth edge (far from the fit) are dropped and the
  // fit repeated; with too few neighbours the own centroid stands.
  const int r = options.subpixel_window;
  auto camera_position = [&](int32_t p, const Sum& own) -> Eigen::Vector2d {
    const Eigen::Vector2d centroid(own.x / own.n, own.y / own.n);
    if (r == 0) return centroid;
    // The window's samples: offset in the projector, weight, centroid.
    constexpr int kMaxSamples = 121;  // r <= 5
    double du[kMaxSamples], dv[kMaxSamples], w[kMaxSamples], cx[kMaxSamples], cy[kMaxSamples];
    int count = 0;
    const int pu = p % pw, pv = p / pw;
    for (int ov = -r; ov <= r; ++ov) {
      for (int ou = -r; ou <= r; ++ou) {
        const int u = pu + ou, v = pv + ov;
        if (u < 0 || v < 0 || u >= pw || v >= ph) continue;
        const int32_t k = slot[static_cast<size_t>(v) * pw + u];
        if (k < 0) continue;
        const Sum& s = sums[static_cast<size_t>(k)];
        du[count] = ou;
        dv[count] = ov;
        w[count] = s.n;
        cx[count] = s.x / s.n;
        cy[count] = s.y / s.n;
        ++count;
      }
    }
    Eigen::Vector2d at;
    for (int pass = 0; pass < 2; ++pass) {
      Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
      Eigen::Matrix<double, 3, 2> b = Eigen::Matrix<double, 3, 2>::Zero();
      int used = 0;
      for (int j = 0; j < count; ++j) {
        if (w[j] <= 0) continue;
        const Eigen::Vector3d row(1, du[j], dv[j]);
        a.noalias() += w[j] * row * row.transpose();
        b.col(0).noalias() += (w[j] * cx[j]) * row;
        b.col(1).noalias() += (w[j] * cy[j]) * row;
        ++used;
      }
      // Without a fit the own centroid stands (on the second pass too: the
      // first pass's fit had the dropped samples of another surface in it).
      if (used < 4) return centroid;
      // Closed-form 3x3 inverse (fast); collinear samples leave it singular.
      const double det = a.determinant(), scale = a.trace();
      if (!(std::abs(det) > 1e-9 * scale * scale * scale)) return centroid;
      const Eigen::Matrix<double, 3, 2> m = a.inverse() * b;
      if (!m.allFinite()) return centroid;
      at = m.row(0).transpose();
      // A sample more than 1.5 camera pixels from the fit is another surface.
      bool dropped = false;
      for (int j = 0; j < count; ++j) {
        if (w[j] <= 0) continue;
        const double ex = m(0, 0) + du[j] * m(1, 0) + dv[j] * m(2, 0) - cx[j];
        const double ey = m(0, 1) + du[j] * m(1, 1) + dv[j] * m(2, 1) - cy[j];
        if (ex * ex + ey * ey > 1.5 * 1.5) {
          w[j] = 0;
          dropped = true;
        }
      }
      if (!dropped) break;
    }
    // Quantisation moves a centroid by well under a pixel; a fit farther from
    // it extrapolates (a footprint cut by an occluding edge or the end of
    // the decoded area, a one-sided window): the measured centroid stands.
    // (On the library's scans this lowers every scene's RMS and normal error
    // a little, e.g. the starfruit 0.132 -> 0.121%, 2.35 -> 2.32 deg.)
    if ((at - centroid).squaredNorm() > 1.0) return centroid;
    return at;
  };
  std::vector<ViewPoint> out;
  out.reserve(sums.size());
  const Eigen::Vector3d oc = camera.center(), op = projector.center();
  for (const Sum& s : sums) {
    const int32_t p = s.p;
    if (s.n < options.min_camera_pixels) continue;
    const Eigen::Vector2d cam_px = camera_position(p, s);
    const Eigen::Vector2d proj_px(p % c.projector_width, p / c.projector_width);
    const Eigen::Vector3d dc = camera.Ray(cam_px), dp = projector.Ray(proj_px);
    // Closest approach of oc + t dc and op + u dp.
    const Eigen::Vector3d w0 = oc - op;
    const double b = dc.dot(dp), d = dc.dot(w0), e = dp.dot(w0);
    const double denom = 1 - b * b;
    if (!(denom > 1e-6)) continue;  // nearly parallel rays: no depth
    const double t = (b * e - d) / denom, u = (e - b * d) / denom;
    if (!(t > 0) || !(u > 0)) continue;
    const Eigen::Vector3d pc = oc + t * dc, pp = op + u * dp;
    if ((pc - pp).norm() > options.max_ray_gap) continue;
    out.push_back({0.5 * (pc + pp), cam_px, p});
  }
  return out;
}

}  // namespace matscan::geometry
