#include "tests/segmentation/reference_felzenszwalb.h"

#include <algorithm>
#include <cmath>
#include <map>

namespace matscan::segmentation::reference {
namespace {

// A float image with (x, y) access, like the original's image<float>.
struct FloatImage {
  int width, height;
  std::vector<float> data;
  FloatImage(int w, int h) : width(w), height(h), data(size_t(w) * h, 0.0f) {}
  float& at(int x, int y) { return data[size_t(y) * width + x]; }
  float at(int x, int y) const { return data[size_t(y) * width + x]; }
};

float Square(float x) { return x * x; }

std::vector<float> MakeGauss(float sigma) {
  sigma = std::max(sigma, 0.01F);
  int len = (int)std::ceil(sigma * 4.0) + 1;
  std::vector<float> mask(len);
  for (int i = 0; i < len; i++) mask[i] = std::exp(-0.5 * Square(i / sigma));
  return mask;
}

void Normalize(std::vector<float>& mask) {
  float sum = 0;
  for (size_t i = 1; i < mask.size(); i++) sum += std::fabs(mask[i]);
  sum = 2 * sum + std::fabs(mask[0]);
  for (float& m : mask) m /= sum;
}

// Convolves along x and writes the result transposed, as convolve_even does.
void ConvolveEven(const FloatImage& src, FloatImage& dst, const std::vector<float>& mask) {
  const int len = (int)mask.size();
  for (int y = 0; y < src.height; y++) {
    for (int x = 0; x < src.width; x++) {
      float sum = mask[0] * src.at(x, y);
      for (int i = 1; i < len; i++) {
        sum += mask[i] * (src.at(std::max(x - i, 0), y) + src.at(std::min(x + i, src.width - 1), y));
      }
      dst.at(y, x) = sum;
    }
  }
}

FloatImage Smooth(const FloatImage& src, float sigma) {
  std::vector<float> mask = MakeGauss(sigma);
  Normalize(mask);
  FloatImage tmp(src.height, src.width);
  FloatImage dst(src.width, src.height);
  ConvolveEven(src, tmp, mask);
  ConvolveEven(tmp, dst, mask);
  return dst;
}

float Diff(const FloatImage& r, const FloatImage& g, const FloatImage& b, int x1, int y1, int x2, int y2) {
  return std::sqrt(Square(r.at(x1, y1) - r.at(x2, y2)) + Square(g.at(x1, y1) - g.at(x2, y2)) +
                   Square(b.at(x1, y1) - b.at(x2, y2)));
}

// The disjoint-set forest of the original: union by rank, sizes at roots.
class Universe {
 public:
  explicit Universe(int n) : rank_(n, 0), parent_(n), size_(n, 1) {
    for (int i = 0; i < n; i++) parent_[i] = i;
  }
  int Find(int x) {
    int y = x;
    while (y != parent_[y]) y = parent_[y];
    parent_[x] = y;
    return y;
  }
  void Join(int x, int y) {
    if (rank_[x] > rank_[y]) {
      parent_[y] = x;
      size_[x] += size_[y];
    } else {
      parent_[x] = y;
      size_[y] += size_[x];
      if (rank_[x] == rank_[y]) rank_[y]++;
    }
  }
  int Size(int x) const { return size_[x]; }

 private:
  std::vector<int> rank_, parent_, size_;
};

}  // namespace

std::vector<int> SegmentGraph(int num_vertices, std::vector<Edge> edges, float c, int min_size) {
  std::stable_sort(edges.begin(), edges.end(), [](const Edge& x, const Edge& y) { return x.w < y.w; });
  Universe u(num_vertices);
  std::vector<float> threshold(num_vertices, c / 1);
  for (const Edge& e : edges) {
    int a = u.Find(e.a);
    int b = u.Find(e.b);
    if (a != b && e.w <= threshold[a] && e.w <= threshold[b]) {
      u.Join(a, b);
      a = u.Find(a);
      threshold[a] = e.w + c / u.Size(a);
    }
  }
  for (const Edge& e : edges) {
    int a = u.Find(e.a);
    int b = u.Find(e.b);
    if (a != b && (u.Size(a) < min_size || u.Size(b) < min_size)) u.Join(a, b);
  }
  std::vector<int> rep(num_vertices);
  for (int v = 0; v < num_vertices; v++) rep[v] = u.Find(v);
  return rep;
}

std::vector<uint32_t> SegmentImage(const RgbImage& image, float sigma, float c, int min_size) {
  const int width = image.width, height = image.height;
  FloatImage r(width, height), g(width, height), b(width, height);
  for (int y = 0; y < height; y++) {
    for (int x = 0; x < width; x++) {
      r.at(x, y) = image.pixel(x, y)[0];
      g.at(x, y) = image.pixel(x, y)[1];
      b.at(x, y) = image.pixel(x, y)[2];
    }
  }
  const FloatImage sr = Smooth(r, sigma), sg = Smooth(g, sigma), sb = Smooth(b, sigma);
  std::vector<Edge> edges;
  for (int y = 0; y < height; y++) {
    for (int x = 0; x < width; x++) {
      const int p = y * width + x;
      if (x < width - 1) edges.push_back({p, p + 1, Diff(sr, sg, sb, x, y, x + 1, y)});
      if (y < height - 1) edges.push_back({p, p + width, Diff(sr, sg, sb, x, y, x, y + 1)});
      if (x < width - 1 && y < height - 1) {
        edges.push_back({p, p + width + 1, Diff(sr, sg, sb, x, y, x + 1, y + 1)});
      }
      if (x < width - 1 && y > 0) edges.push_back({p, p - width + 1, Diff(sr, sg, sb, x, y, x + 1, y - 1)});
    }
  }
  return Canonical(SegmentGraph(width * height, std::move(edges), c, min_size));
}

std::vector<uint32_t> SegmentStack(const std::vector<RgbImage>& images, float sigma, float c, int min_size,
                                   int metric, int skip_dark, int skip_bright) {
  const int width = images[0].width, height = images[0].height, n = (int)images.size();
  std::vector<FloatImage> sr, sg, sb;
  std::vector<std::vector<bool>> skipped(n, std::vector<bool>(size_t(width) * height, false));
  std::vector<float> mask = MakeGauss(sigma);
  Normalize(mask);
  int reach = 0;
  for (int i = 0; i < (int)mask.size(); i++) {
    if (mask[i] > 0) reach = i;
  }
  for (int i = 0; i < n; i++) {
    FloatImage r(width, height), g(width, height), b(width, height);
    for (int y = 0; y < height; y++) {
      for (int x = 0; x < width; x++) {
        r.at(x, y) = images[i].pixel(x, y)[0];
        g.at(x, y) = images[i].pixel(x, y)[1];
        b.at(x, y) = images[i].pixel(x, y)[2];
      }
    }
    sr.push_back(Smooth(r, sigma));
    sg.push_back(Smooth(g, sigma));
    sb.push_back(Smooth(b, sigma));
    for (int y = 0; y < height; y++) {
      for (int x = 0; x < width; x++) {
        bool skip = false;
        for (int yy = std::max(0, y - reach); yy <= std::min(height - 1, y + reach); yy++) {
          for (int xx = std::max(0, x - reach); xx <= std::min(width - 1, x + reach); xx++) {
            const uint8_t* p = images[i].pixel(xx, yy);
            const int v = std::max({p[0], p[1], p[2]});
            if ((skip_dark >= 0 && v <= skip_dark) || (skip_bright <= 255 && v >= skip_bright)) skip = true;
          }
        }
        skipped[i][size_t(y) * width + x] = skip;
      }
    }
  }
  auto combine = [&](std::vector<float> v) {
    if (metric == 0) {
      float sum = 0;
      for (float x : v) sum += x;
      return sum / v.size();
    }
    if (metric == 2) return *std::max_element(v.begin(), v.end());
    std::sort(v.begin(), v.end());
    const size_t m = v.size();
    return (m & 1) ? v[m / 2] : 0.5f * (v[m / 2 - 1] + v[m / 2]);
  };
  auto weight = [&](int x1, int y1, int x2, int y2) {
    std::vector<float> all, kept;
    for (int i = 0; i < n; i++) {
      const float d = Diff(sr[i], sg[i], sb[i], x1, y1, x2, y2);
      all.push_back(d);
      if (!skipped[i][size_t(y1) * width + x1] && !skipped[i][size_t(y2) * width + x2]) kept.push_back(d);
    }
    return combine(kept.empty() ? all : kept);
  };
  std::vector<Edge> edges;
  for (int y = 0; y < height; y++) {
    for (int x = 0; x < width; x++) {
      const int p = y * width + x;
      if (x < width - 1) edges.push_back({p, p + 1, weight(x, y, x + 1, y)});
      if (y < height - 1) edges.push_back({p, p + width, weight(x, y, x, y + 1)});
      if (x < width - 1 && y < height - 1) edges.push_back({p, p + width + 1, weight(x, y, x + 1, y + 1)});
      if (x < width - 1 && y > 0) edges.push_back({p, p - width + 1, weight(x, y, x + 1, y - 1)});
    }
  }
  return Canonical(SegmentGraph(width * height, std::move(edges), c, min_size));
}

std::vector<uint32_t> Canonical(const std::vector<int>& representative) {
  std::map<int, uint32_t> id;
  std::vector<uint32_t> out(representative.size());
  for (size_t v = 0; v < representative.size(); v++) {
    auto [it, inserted] = id.emplace(representative[v], static_cast<uint32_t>(id.size() + 1));
    out[v] = it->second;
  }
  return out;
}

}  // namespace matscan::segmentation::reference
