#include "worker/segmentation/image_segmentation.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "worker/segmentation/felzenszwalb_core.h"

// This file is compiled with -ffp-contract=off (see CMakeLists.txt): the
// smoothing and the differences must round exactly like the original
// program's float arithmetic, or edges that tie or nearly tie would sort
// differently and the partition would not be the original's.

namespace matscan::segmentation {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// Offsets of the four edges of pixel (x, y): right, down, down-right, up-right.
constexpr int kDx[4] = {1, 0, 1, 1};
constexpr int kDy[4] = {0, 1, 1, -1};

// The row kernels, with AVX2 where the CPU has it: the same float
// operations in the same order either way, so the values do not depend on
// the instruction set (and this file is compiled without FMA contraction).
//
// dst[x] = m[0] * c[x] + sum_i m[i] * (c[x - i] + c[x + i]), added tap by tap
// as the original's convolve_even does; c is padded by len - 1 each side.
// For the common lengths the taps are unrolled, so that each output is
// summed in a register (the same operations in the same order); inlined,
// so that they get the caller's instruction set.
template <int kLen>
__attribute__((always_inline)) inline void ConvolveRowFixed(const float* c, int width, const float* m, float* dst) {
  for (int x = 0; x < width; ++x) {
    float s = m[0] * c[x];
    for (int i = 1; i < kLen; ++i) s += m[i] * (c[x - i] + c[x + i]);
    dst[x] = s;
  }
}
__attribute__((target_clones("avx2", "default"))) void ConvolveRow(const float* c, int width,
                                                                   const float* m, int len,
                                                                   float* dst) {
  switch (len) {
    case 3: return ConvolveRowFixed<3>(c, width, m, dst);
    case 4: return ConvolveRowFixed<4>(c, width, m, dst);
    case 5: return ConvolveRowFixed<5>(c, width, m, dst);
    case 6: return ConvolveRowFixed<6>(c, width, m, dst);
    case 7: return ConvolveRowFixed<7>(c, width, m, dst);
  }
  for (int x = 0; x < width; ++x) dst[x] = m[0] * c[x];
  for (int i = 1; i < len; ++i) {
    const float mi = m[i];
    const float* left = c - i;
    const float* right = c + i;
    for (int x = 0; x < width; ++x) dst[x] += mi * (left[x] + right[x]);
  }
}
// The same across rows: rows[len - 1 + j] is row y + j, j in (-len, len).
template <int kLen>
__attribute__((always_inline)) inline void ConvolveColumnsFixed(const float* const* rows, int width, const float* m, float* dst) {
  const float* r[2 * kLen - 1];
  for (int j = 0; j < 2 * kLen - 1; ++j) r[j] = rows[j];
  for (int x = 0; x < width; ++x) {
    float s = m[0] * r[kLen - 1][x];
    for (int i = 1; i < kLen; ++i) s += m[i] * (r[kLen - 1 - i][x] + r[kLen - 1 + i][x]);
    dst[x] = s;
  }
}
__attribute__((target_clones("avx2", "default"))) void ConvolveColumns(const float* const* rows,
                                                                       int width, const float* m,
                                                                       int len, float* dst) {
  switch (len) {
    case 3: return ConvolveColumnsFixed<3>(rows, width, m, dst);
    case 4: return ConvolveColumnsFixed<4>(rows, width, m, dst);
    case 5: return ConvolveColumnsFixed<5>(rows, width, m, dst);
    case 6: return ConvolveColumnsFixed<6>(rows, width, m, dst);
    case 7: return ConvolveColumnsFixed<7>(rows, width, m, dst);
  }
  const float* centre = rows[len - 1];
  for (int x = 0; x < width; ++x) dst[x] = m[0] * centre[x];
  for (int i = 1; i < len; ++i) {
    const float mi = m[i];
    const float* up = rows[len - 1 - i];
    const float* down = rows[len - 1 + i];
    for (int x = 0; x < width; ++x) dst[x] += mi * (up[x] + down[x]);
  }
}

// An interleaved RGB row to three float rows.
__attribute__((target_clones("avx2", "default"))) void Deinterleave(const uint8_t* rgb, int width,
                                                                    float* r, float* g, float* b) {
  for (int x = 0; x < width; ++x) {
    r[x] = rgb[3 * x];
    g[x] = rgb[3 * x + 1];
    b[x] = rgb[3 * x + 2];
  }
}

// Smooths horizontal bands of one image, planar float output. The order of
// the float operations per output value is the original program's (two
// passes of convolve_even: along x, then along y), so the values are
// bit-identical; the loops run over whole rows so that they vectorise.
// Rows smoothed along x are kept from one call to the next: consecutive
// bands of one image share 2 (len - 1) of them. (Only a single image gains:
// a stack smooths every image's band in turn, and the cache holds one image.)
class BandSmoother {
 public:
  // Its buffers, kept by the caller (a workspace) between smoothers.
  struct Storage {
    std::vector<float> padded;
    std::vector<float> horizontal;
    std::vector<const float*> rows;
  };

  BandSmoother(int width, int height, std::vector<float> mask, Storage& storage)
      : width_(width),
        height_(height),
        mask_(std::move(mask)),
        len_(static_cast<int>(mask_.size())),
        padded_(storage.padded),
        horizontal_(storage.horizontal),
        rows_(storage.rows) {
    padded_.resize(3 * (width_ + 2 * (len_ - 1)));
  }

  // Smooths rows [r0, r1) of `rgb` into out[(row - r0) * 3 + c][x].
  void Smooth(const uint8_t* rgb, int r0, int r1, std::vector<float>* out) {
    const int h0 = std::max(0, r0 - (len_ - 1));
    const int h1 = std::min(height_, r1 + (len_ - 1));
    const size_t row_floats = 3 * size_t(width_);
    // Rows [h0, h1) along x, reusing those the last call computed.
    int have1 = h0;
    if (rgb == cached_rgb_ && h0 >= cached0_ && h0 < cached1_) {
      have1 = std::min(cached1_, h1);
      std::memmove(horizontal_.data(), &horizontal_[(h0 - cached0_) * row_floats],
                   sizeof(float) * (have1 - h0) * row_floats);
    }
    horizontal_.resize(static_cast<size_t>(h1 - h0) * row_floats);
    for (int y = have1; y < h1; ++y) Horizontal(rgb, y, &horizontal_[(y - h0) * row_floats]);
    cached_rgb_ = rgb;
    cached0_ = h0;
    cached1_ = h1;

    out->resize(static_cast<size_t>(r1 - r0) * row_floats);
    std::vector<const float*>& rows = rows_;
    rows.resize(2 * len_ - 1);
    for (int y = r0; y < r1; ++y) {
      for (int c = 0; c < 3; ++c) {
        for (int j = 1 - len_; j < len_; ++j) {
          const int yy = std::clamp(y + j, 0, height_ - 1);
          rows[len_ - 1 + j] = &horizontal_[((yy - h0) * 3 + c) * size_t(width_)];
        }
        ConvolveColumns(rows.data(), width_, mask_.data(), len_,
                        &(*out)[((y - r0) * 3 + c) * size_t(width_)]);
      }
    }
  }

 private:
  // Row y along x, its three channels to dst[c * width + x].
  void Horizontal(const uint8_t* rgb, int y, float* dst) {
    const int pad = len_ - 1;
    const int stride = width_ + 2 * pad;
    const uint8_t* row = rgb + static_cast<size_t>(y) * width_ * 3;
    float* p[3] = {padded_.data(), padded_.data() + stride, padded_.data() + 2 * stride};
    // Replicated borders are the original's clamped indices.
    Deinterleave(row, width_, p[0] + pad, p[1] + pad, p[2] + pad);
    for (int c = 0; c < 3; ++c) {
      for (int i = 0; i < pad; ++i) {
        p[c][i] = row[c];
        p[c][pad + width_ + i] = row[3 * (width_ - 1) + c];
      }
      ConvolveRow(p[c] + pad, width_, mask_.data(), len_, dst + c * size_t(width_));
    }
  }

  int width_;
  int height_;
  std::vector<float> mask_;
  int len_;
  std::vector<float>& padded_;
  std::vector<float>& horizontal_;
  std::vector<const float*>& rows_;
  const uint8_t* cached_rgb_ = nullptr;
  int cached0_ = 0, cached1_ = 0;
};

// The colour differences of one image along one edge direction of row y:
// d[x] = |S(x, y) - S(x + dx, y + dy)| for x in [0, count).
__attribute__((target_clones("avx2", "default"))) void RowDifferences(const float* const a[3],
                                                                      const float* const b[3],
                                                                      int count, float* d) {
  for (int x = 0; x < count; ++x) {
    const float dr = a[0][x] - b[0][x];
    const float dg = a[1][x] - b[1][x];
    const float db = a[2][x] - b[2][x];
    d[x] = std::sqrt(dr * dr + dg * dg + db * db);
  }
}

// The same as keys (internal::FloatKey), for a single image's weights.
__attribute__((target_clones("avx2", "default"))) void RowKeys(const float* const a[3],
                                                               const float* const b[3], int count,
                                                               uint32_t* key) {
  for (int x = 0; x < count; ++x) {
    const float dr = a[0][x] - b[0][x];
    const float dg = a[1][x] - b[1][x];
    const float db = a[2][x] - b[2][x];
    key[x] = internal::FloatKey(std::sqrt(dr * dr + dg * dg + db * db));
  }
}

// The comparators of a sorting network for n inputs: Batcher's merge
// exchange (Knuth, TAOCP 5.2.2 Algorithm M), any n. Applying (a, b) as
// (min, max) in order sorts; about n log^2 n / 4 comparators.
std::vector<std::pair<int, int>> SortingNetwork(int n) {
  std::vector<std::pair<int, int>> out;
  if (n < 2) return out;
  int t = 0;
  while ((1 << t) < n) ++t;
  for (int p = 1 << (t - 1); p > 0; p >>= 1) {
    int q = 1 << (t - 1), r = 0, d = p;
    for (;;) {
      for (int i = 0; i + d < n; ++i) {
        if ((i & p) == r) out.emplace_back(i, i + d);
      }
      if (q == p) break;
      d = q - p;
      q >>= 1;
      r = p;
    }
  }
  return out;
}

// The forest stores pixels in 4x4 tiles (a tile's 16 vertices are adjacent
// in memory), so the two ends of an edge, and usually their roots, share
// cache lines: the merge phase visits edges in weight order, which is no
// spatial order at all, and is bound by cache misses. An edge's payload is
// its tiled vertex times 4 plus its direction; slots are (pixel, direction)
// in raster order, so ties sort in raster order.
class TiledGrid {
 public:
  TiledGrid(int width, int height)
      : width_(width), height_(height), tiles_x_((width + 3) / 4), tiles_y_((height + 3) / 4) {
    // The step to each neighbour depends only on the direction and the
    // position in the tile: a table indexed by the payload's low 6 bits, so
    // that decoding an edge never branches (sorted edges come in random
    // directions and positions).
    for (int dir = 0; dir < 4; ++dir) {
      for (int local = 0; local < 16; ++local) {
        const int x = 4 + (local & 3), y = 4 + (local >> 2);  // a tile away from the border
        const int64_t from = Vertex(x, y);
        step_[local * 4 + dir] = static_cast<int32_t>(Vertex(x + kDx[dir], y + kDy[dir]) - from);
      }
    }
  }
  uint32_t vertices() const { return static_cast<uint32_t>(tiles_x_) * tiles_y_ * 16; }
  uint32_t Vertex(int x, int y) const {
    return ((static_cast<uint32_t>(y >> 2) * tiles_x_ + (x >> 2)) << 4) | ((y & 3) << 2) | (x & 3);
  }

  // The graph interface of internal::Segment. Branch-free (a store to both
  // lists, one count advanced): which list a slot goes to is as good as
  // random.
  // keys[dir * pixels + pixel], slots (pixel, dir) in raster order.
  size_t Split(const uint32_t* keys, uint32_t cut, uint64_t* light, uint64_t* heavy) const {
    const size_t pixels = size_t(width_) * height_;
    size_t n = 0, h = 0;
    for (int y = 0; y < height_; ++y) {
      const uint32_t* row[4];
      for (int dir = 0; dir < 4; ++dir) row[dir] = keys + dir * pixels + size_t(y) * width_;
      const uint32_t row_vertex = Vertex(0, y);
      for (int x = 0; x < width_; ++x) {
        const uint32_t t = (row_vertex + ((x >> 2) << 4) + (x & 3)) << 2;
        for (int dir = 0; dir < 4; ++dir) {
          const uint32_t key = row[dir][x];
          const uint64_t item = internal::Item(key, t + dir);
          light[n] = item;
          heavy[h] = item;
          n += key < cut;
          h += key - cut < internal::kNoEdge - cut;  // cut <= key < kNoEdge
        }
      }
    }
    return n;
  }

  void Ends(uint32_t payload, uint32_t* a, uint32_t* b) const {
    *a = payload >> 2;
    *b = *a + step_[payload & 63];
  }

 private:
  int width_;
  int height_;
  uint32_t tiles_x_;
  uint32_t tiles_y_;
  int32_t step_[64];
};

std::string SizeText(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

}  // namespace

const char* StackMetricName(StackMetric metric) {
  switch (metric) {
    case StackMetric::kMean: return "mean";
    case StackMetric::kMedian: return "median";
    case StackMetric::kMax: return "max";
  }
  return "?";
}

bool ParseStackMetric(const std::string& name, StackMetric* metric) {
  if (name == "mean") *metric = StackMetric::kMean;
  else if (name == "median") *metric = StackMetric::kMedian;
  else if (name == "max") *metric = StackMetric::kMax;
  else return false;
  return true;
}

std::string StackSegmentationOptions::Check() const {
  if (!(sigma >= 0) || !std::isfinite(sigma) || sigma > 100) return "sigma must be in [0, 100]";
  if (std::string e = graph().Check(); !e.empty()) return e;
  if (metric != StackMetric::kMean && metric != StackMetric::kMedian && metric != StackMetric::kMax) {
    return "metric must be mean, median or max";
  }
  if (skip_dark > 255) return "skip_dark must be <= 255 (< 0 turns dark skipping off)";
  if (skip_bright < 0) return "skip_bright must be >= 0 (> 255 turns bright skipping off)";
  if (skip_dark >= 0 && skip_bright <= 255 && skip_bright <= skip_dark) {
    return "skip_bright must be greater than skip_dark (or every pixel is skipped)";
  }
  if (bilateral) {
    if (bilateral_diameter < 1 || bilateral_diameter > 31) return "bilateral_diameter must be in [1, 31]";
    if (!(bilateral_sigma_color > 0)) return "bilateral_sigma_color must be > 0";
    if (!(bilateral_sigma_space > 0)) return "bilateral_sigma_space must be > 0";
  }
  return "";
}

std::vector<float> SmoothingMask(float sigma) {
  // The original program's make_fgauss and normalize, operation for operation.
  sigma = std::max(sigma, 0.01F);
  const int len = static_cast<int>(std::ceil(sigma * 4.0)) + 1;
  std::vector<float> mask(len);
  for (int i = 0; i < len; ++i) {
    const float r = i / sigma;
    mask[i] = static_cast<float>(std::exp(-0.5 * (r * r)));
  }
  float sum = 0;
  for (int i = 1; i < len; ++i) sum += std::fabs(mask[i]);
  sum = 2 * sum + std::fabs(mask[0]);
  for (int i = 0; i < len; ++i) mask[i] /= sum;
  return mask;
}

struct SegmentationWorkspace::Impl {
  internal::Workspace core;
  internal::Buffer<uint32_t> keys;
  // The weight stage's, by band.
  BandSmoother::Storage smoother;
  std::vector<float> smoothed, diff, acc_all, acc_kept, values, chunk_values;
  std::vector<uint8_t> skipped, raw_flags, row_flags, kept_flags;
  std::vector<uint16_t> kept_count;
  std::vector<int> chunk_count;
};
SegmentationWorkspace::SegmentationWorkspace() : impl_(std::make_unique<Impl>()) {}
SegmentationWorkspace::~SegmentationWorkspace() = default;

StackSegmentation SegmentImageStack(std::span<const RgbImage> images, const Mask* mask,
                                    const StackSegmentationOptions& options,
                                    SegmentationWorkspace* workspace) {
  if (std::string e = options.Check(); !e.empty()) {
    throw std::invalid_argument("segmentation options: " + e);
  }
  const Clock::time_point t_start = Clock::now();
  StackSegmentation result;
  auto refuse = [&](std::string message) {
    result.status = SegmentationStatus::kBadInput;
    result.message = std::move(message);
    return result;
  };
  if (images.empty()) return refuse("no images");
  const int width = images[0].width;
  const int height = images[0].height;
  if (width <= 0 || height <= 0) return refuse("image 1 is empty");
  if (images.size() > 65535) return refuse("more than 65535 images");
  // (Counted in 4x4 tiles, as the forest stores them: an edge's payload is
  // its tiled vertex times 4 plus its direction, in 32 bits.)
  if (uint64_t{(static_cast<uint32_t>(width) + 3) / 4} * ((static_cast<uint32_t>(height) + 3) / 4) * 16 >
      (uint64_t{1} << 30)) {
    return refuse("image 1 has more than 2^30 pixels (counted in whole 4x4 tiles)");
  }
  for (size_t i = 0; i < images.size(); ++i) {
    const RgbImage& im = images[i];
    if (im.width != width || im.height != height) {
      return refuse("image " + std::to_string(i + 1) + " is " + SizeText(im.width, im.height) +
                    ", image 1 is " + SizeText(width, height));
    }
    if (im.rgb.size() != im.pixels() * 3) {
      return refuse("image " + std::to_string(i + 1) + " has " + std::to_string(im.rgb.size()) +
                    " bytes, not 3 per pixel");
    }
  }
  if (mask && (mask->width != width || mask->height != height ||
               mask->inside.size() != static_cast<size_t>(width) * height)) {
    return refuse("the mask is " + SizeText(mask->width, mask->height) + ", the images are " +
                  SizeText(width, height));
  }
  const size_t num_pixels = static_cast<size_t>(width) * height;
  const TiledGrid grid(width, height);
  const int n_images = static_cast<int>(images.size());

  // Bilateral pre-filter: the Gaussian and the differences then read the
  // filtered copies; skipping still judges the input pixels.
  std::vector<RgbImage> filtered;
  std::vector<const uint8_t*> source(n_images);
  for (int i = 0; i < n_images; ++i) source[i] = images[i].rgb.data();
  if (options.bilateral) {
    const Clock::time_point t0 = Clock::now();
    filtered.resize(n_images);
    for (int i = 0; i < n_images; ++i) {
      filtered[i] = {width, height, std::vector<uint8_t>(num_pixels * 3)};
      const cv::Mat in(height, width, CV_8UC3, const_cast<uint8_t*>(images[i].rgb.data()));
      cv::Mat out(height, width, CV_8UC3, filtered[i].rgb.data());
      cv::bilateralFilter(in, out, options.bilateral_diameter, options.bilateral_sigma_color,
                          options.bilateral_sigma_space, cv::BORDER_REPLICATE);
      source[i] = filtered[i].rgb.data();
    }
    result.timings.filter_seconds = Since(t0);
  }

  const Clock::time_point t_weights = Clock::now();
  const bool skip_dark = options.skip_dark >= 0;
  const bool skip_bright = options.skip_bright <= 255;
  const bool skipping = skip_dark || skip_bright;
  const StackMetric metric = n_images == 1 ? StackMetric::kMax : options.metric;
  const bool median = metric == StackMetric::kMedian;
  const bool single = n_images == 1 && !skipping;

  // Bands of rows keep the working set in cache; for the median every
  // image's differences of the band are held at once, so its bands shrink
  // with the stack to stay near 32 MB.
  int band = 32;
  if (median) {
    const size_t per_row = size_t(n_images) * 4 * width * sizeof(float);
    band = static_cast<int>(std::clamp<size_t>((size_t{32} << 20) / per_row, 1, 32));
  }
  const size_t band_edges = size_t(band) * width;  // per direction

  std::unique_ptr<SegmentationWorkspace> own;
  if (!workspace) workspace = (own = std::make_unique<SegmentationWorkspace>()).get();
  SegmentationWorkspace::Impl& wk = *workspace->impl_;
  const std::vector<float> gauss = SmoothingMask(static_cast<float>(options.sigma));
  BandSmoother smoother(width, height, gauss, wk.smoother);
  // How far a pixel's smoothed value reaches: the last nonzero tap.
  int reach = 0;
  for (int t = 0; t < static_cast<int>(gauss.size()); ++t) {
    if (gauss[t] > 0) reach = t;
  }
  std::vector<float>& smoothed = wk.smoothed;
  std::vector<uint8_t>& skipped = wk.skipped;  // per pixel
  std::vector<uint8_t>& raw_flags = wk.raw_flags;
  std::vector<uint8_t>& row_flags = wk.row_flags;
  std::vector<float>& diff = wk.diff;
  diff.resize(width);
  // Accumulators, [direction][row in band * width + x].
  std::vector<float>& acc_all = wk.acc_all;
  std::vector<float>& acc_kept = wk.acc_kept;
  std::vector<float>& values = wk.values;
  std::vector<uint16_t>& kept_count = wk.kept_count;
  std::vector<uint8_t>& kept_flags = wk.kept_flags;
  acc_all.resize(4 * band_edges);
  acc_kept.resize(skipping && !median ? 4 * band_edges : 0);
  kept_count.resize(skipping && !median ? 4 * band_edges : 0);
  values.resize(median ? size_t(n_images) * 4 * band_edges : 0);
  kept_flags.resize(median && skipping ? size_t(n_images) * 4 * band_edges : 0);
  std::vector<float>& chunk_values = wk.chunk_values;
  std::vector<int>& chunk_count = wk.chunk_count;
  chunk_values.resize(median && skipping ? size_t(256) * n_images : 0);
  chunk_count.resize(median && skipping ? 256 : 0);
  const std::vector<std::pair<int, int>> network =
      median ? SortingNetwork(n_images) : std::vector<std::pair<int, int>>{};

  // One key per slot (pixel, direction), by direction, kNoEdge where the
  // neighbour is outside the image or the mask, and their histogram: image
  // weights lie in [0, sqrt(3) * 255].
  internal::Workspace& ws = wk.core;
  uint32_t* keys = wk.keys.Reserve(num_pixels * 4);
  ws.coarse.Reset(internal::FloatKey(0.0f), internal::FloatKey(442.0f));
  size_t num_edges = 0;
  for (int y0 = 0; y0 < height; y0 += band) {
    const int y1 = std::min(height, y0 + band);
    const int r0 = std::max(0, y0 - 1);
    const int r1 = std::min(height, y1 + 1);
    if (!acc_kept.empty()) {
      std::fill(acc_kept.begin(), acc_kept.end(), metric == StackMetric::kMax ? -1.0f : 0.0f);
      std::fill(kept_count.begin(), kept_count.end(), 0);
    }
    for (int i = 0; i < n_images; ++i) {
      smoother.Smooth(source[i], r0, r1, &smoothed);
      if (skipping) {
        // A pixel is skipped when any input pixel its smoothed value draws
        // on is dark or bright: the Gaussian spreads a saturated highlight
        // or a black shadow over its neighbours, whose values are then no
        // more reliable than the pixel's own.
        const int q0 = std::max(0, r0 - reach), q1 = std::min(height, r1 + reach);
        raw_flags.assign(size_t(q1 - q0) * width, 0);
        const uint8_t* raw = images[i].rgb.data() + size_t(q0) * width * 3;
        for (size_t p = 0; p < raw_flags.size(); ++p) {
          const int v = std::max({raw[3 * p], raw[3 * p + 1], raw[3 * p + 2]});
          raw_flags[p] = (skip_dark && v <= options.skip_dark) || (skip_bright && v >= options.skip_bright);
        }
        // Dilate by `reach`: along rows with a running count, then across.
        row_flags.assign(raw_flags.size(), 0);
        for (int y = q0; y < q1; ++y) {
          const uint8_t* in = &raw_flags[size_t(y - q0) * width];
          uint8_t* out = &row_flags[size_t(y - q0) * width];
          int count = 0;
          for (int x = 0; x < std::min(width, reach); ++x) count += in[x];
          for (int x = 0; x < width; ++x) {
            if (x + reach < width) count += in[x + reach];
            if (x - reach - 1 >= 0) count -= in[x - reach - 1];
            out[x] = count > 0;
          }
        }
        skipped.assign(size_t(r1 - r0) * width, 0);
        for (int y = r0; y < r1; ++y) {
          uint8_t* out = &skipped[size_t(y - r0) * width];
          for (int yy = std::max(q0, y - reach); yy <= std::min(q1 - 1, y + reach); ++yy) {
            const uint8_t* in = &row_flags[size_t(yy - q0) * width];
            for (int x = 0; x < width; ++x) out[x] |= in[x];
          }
        }
      }
      for (int y = y0; y < y1; ++y) {
        for (int dir = 0; dir < 4; ++dir) {
          const int yn = y + kDy[dir];
          if (yn < 0 || yn >= height) continue;
          const int count = width - kDx[dir];
          if (count <= 0) continue;
          const float* a[3];
          const float* b[3];
          for (int c = 0; c < 3; ++c) {
            a[c] = &smoothed[((y - r0) * 3 + c) * size_t(width)];
            b[c] = &smoothed[((yn - r0) * 3 + c) * size_t(width)] + kDx[dir];
          }
          if (single) {
            // One image without skipping: its differences are the weights.
            RowKeys(a, b, count, keys + dir * num_pixels + size_t(y) * width);
            continue;
          }
          const size_t base = dir * band_edges + size_t(y - y0) * width;
          // The first image's differences go straight into the sums and
          // maxima: 0 + d and max(0, d) are d (d >= 0).
          float* all = &acc_all[base];
          float* out = median ? &values[(size_t(i) * 4) * band_edges + base] : i == 0 ? all : diff.data();
          RowDifferences(a, b, count, out);
          const uint8_t* skip_a = skipping ? &skipped[size_t(y - r0) * width] : nullptr;
          const uint8_t* skip_b = skipping ? &skipped[size_t(yn - r0) * width] + kDx[dir] : nullptr;
          if (median) {
            if (skipping) {
              uint8_t* flags = &kept_flags[(size_t(i) * 4) * band_edges + base];
              for (int x = 0; x < count; ++x) flags[x] = !(skip_a[x] | skip_b[x]);
            }
            continue;
          }
          if (i > 0 && metric == StackMetric::kMean) {
            for (int x = 0; x < count; ++x) all[x] += out[x];
          } else if (i > 0) {
            for (int x = 0; x < count; ++x) all[x] = std::max(all[x], out[x]);
          }
          if (skipping) {
            float* kept = &acc_kept[base];
            uint16_t* n_kept = &kept_count[base];
            for (int x = 0; x < count; ++x) {
              if (skip_a[x] | skip_b[x]) continue;
              kept[x] = metric == StackMetric::kMean ? kept[x] + out[x] : std::max(kept[x], out[x]);
              ++n_kept[x];
            }
          }
        }
      }
    }
    if (median) {
      // The medians of the band, into acc_all. A sorting network (Batcher's
      // merge exchange) runs over the images' rows of differences, chunk by
      // chunk so that a chunk of every image stays in L2: min and max of
      // two rows, which vectorises across edges, where a per-edge sort or
      // selection branches unpredictably on every comparison. With
      // skipping, a second pass sorts the kept values (the others as +inf)
      // and takes the middle of the kept ones.
      constexpr size_t kChunk = 256;
      const size_t total = 4 * band_edges;
      for (size_t c0 = 0; c0 < total; c0 += kChunk) {
        const size_t chunk = std::min(kChunk, total - c0);
        auto row = [&](int i) { return &values[size_t(i) * total + c0]; };
        if (skipping) {
          // The kept count per edge, and the skipped values out of the way.
          for (size_t x = 0; x < chunk; ++x) chunk_count[x] = 0;
          for (int i = 0; i < n_images; ++i) {
            const uint8_t* f = &kept_flags[size_t(i) * total + c0];
            const float* v = row(i);
            float* k = &chunk_values[size_t(i) * kChunk];
            for (size_t x = 0; x < chunk; ++x) {
              k[x] = f[x] ? v[x] : HUGE_VALF;
              chunk_count[x] += f[x];
            }
          }
          for (const auto& [a, b] : network) {
            float* u = &chunk_values[size_t(a) * kChunk];
            float* w = &chunk_values[size_t(b) * kChunk];
            for (size_t x = 0; x < chunk; ++x) {
              const float lo = std::min(u[x], w[x]), hi = std::max(u[x], w[x]);
              u[x] = lo, w[x] = hi;
            }
          }
        }
        for (const auto& [a, b] : network) {
          float* u = row(a);
          float* w = row(b);
          for (size_t x = 0; x < chunk; ++x) {
            const float lo = std::min(u[x], w[x]), hi = std::max(u[x], w[x]);
            u[x] = lo, w[x] = hi;
          }
        }
        const float* mid = row(n_images / 2);
        const float* below = row((n_images - 1) / 2);
        for (size_t x = 0; x < chunk; ++x) {
          float w = (n_images & 1) ? mid[x] : 0.5f * (below[x] + mid[x]);
          const int k = skipping ? chunk_count[x] : 0;
          if (k > 0) {
            const float m = chunk_values[size_t(k / 2) * kChunk + x];
            w = (k & 1) ? m : 0.5f * (chunk_values[size_t(k / 2 - 1) * kChunk + x] + m);
          }
          acc_all[c0 + x] = w;
        }
      }
    }
    // The band's final weights, row by row, as keys in their slots: kNoEdge
    // where there is none (the neighbour is outside the image or the mask).
    for (int y = y0; y < y1; ++y) {
      for (int dir = 0; dir < 4; ++dir) {
        const int yn = y + kDy[dir];
        const int count = yn < 0 || yn >= height ? 0 : width - kDx[dir];
        const size_t e0 = dir * band_edges + size_t(y - y0) * width;
        const float* all = &acc_all[e0];
        uint32_t* out = keys + dir * num_pixels + size_t(y) * width;
        if (single) {
          // Written already.
        } else if (median || (metric == StackMetric::kMax && !skipping)) {
          for (int x = 0; x < count; ++x) out[x] = internal::FloatKey(all[x]);
        } else if (!skipping) {
          const float n = static_cast<float>(n_images);
          for (int x = 0; x < count; ++x) out[x] = internal::FloatKey(all[x] / n);
        } else {
          const float* kept = &acc_kept[e0];
          const uint16_t* n_kept = &kept_count[e0];
          const bool mean = metric == StackMetric::kMean;
          const float n = static_cast<float>(n_images);
          for (int x = 0; x < count; ++x) {
            float w;
            if (n_kept[x] > 0) {
              w = mean ? kept[x] / n_kept[x] : kept[x];
            } else {
              w = mean ? all[x] / n : all[x];
            }
            out[x] = internal::FloatKey(w);
          }
        }
        for (int x = count; x < width; ++x) out[x] = internal::kNoEdge;
        int edges = count;
        if (mask && count > 0) {
          const uint8_t* inside = mask->inside.data() + size_t(y) * width;
          const uint8_t* other = mask->inside.data() + size_t(yn) * width + kDx[dir];
          for (int x = 0; x < count; ++x) {
            const bool none = !inside[x] || !other[x];
            if (none) out[x] = internal::kNoEdge;
            edges -= none;
          }
        }
        // The histogram of every fourth row is plenty for the stages.
        if (y % 4 == 0) ws.coarse.AddSlots(out, width);
        num_edges += edges;
      }
    }
  }
  ws.coarse.set_edges(num_edges);
  result.timings.weights_seconds = Since(t_weights);

  const Clock::time_point t_merge = Clock::now();
  const float k = static_cast<float>(options.k);
  ws.forest.Reset(grid.vertices(), k);
  internal::Segment({keys, num_pixels * 4}, grid, k, options.min_size, ws);
  internal::Forest& forest = ws.forest;
  // Regions numbered 1.. in raster order of their first pixel. A
  // component's vertices are all unmasked pixels or a single vertex (only
  // unmasked pixels have edges), so its size is its region's.
  forest.Flatten();
  result.labels.width = width;
  result.labels.height = height;
  result.labels.labels.resize(num_pixels);
  std::vector<uint32_t>& id_of_root = ws.ids;
  id_of_root.assign(grid.vertices(), 0);
  for (int y = 0; y < height; ++y) {
    uint32_t* out = &result.labels.labels[size_t(y) * width];
    const uint8_t* inside = mask ? &mask->inside[size_t(y) * width] : nullptr;
    for (int x = 0; x < width; ++x) {
      if (inside && !inside[x]) {
        out[x] = 0;
        continue;
      }
      const uint32_t root = forest.Parent(grid.Vertex(x, y));
      uint32_t& id = id_of_root[root];
      if (id == 0) {
        result.sizes.push_back(forest.Size(root));
        id = static_cast<uint32_t>(result.sizes.size());
      }
      out[x] = id;
    }
  }
  result.timings.sort_seconds = ws.sort_seconds;
  result.timings.merge_seconds = Since(t_merge) - ws.sort_seconds;
  result.timings.total_seconds = Since(t_start);
  result.status = SegmentationStatus::kOk;
  return result;
}

}  // namespace matscan::segmentation
