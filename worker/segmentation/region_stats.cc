#include "worker/segmentation/region_stats.h"

#include <algorithm>
#include <cmath>

namespace matscan::segmentation {

bool ComputeRegionStrips(const LabelImage& labels, std::span<const RgbImage> images, RegionStrips* out,
                         std::string* error) {
  *out = {};
  if (images.empty()) {
    *error = "no images";
    return false;
  }
  for (size_t i = 0; i < images.size(); ++i) {
    if (images[i].width != labels.width || images[i].height != labels.height) {
      *error = "the labels are " + std::to_string(labels.width) + "x" + std::to_string(labels.height) + ", image " +
               std::to_string(i + 1) + " is " + std::to_string(images[i].width) + "x" +
               std::to_string(images[i].height);
      return false;
    }
  }
  uint32_t max_label = 0;
  for (uint32_t l : labels.labels) max_label = std::max(max_label, l);
  std::vector<int32_t> index(size_t(max_label) + 1, -1);
  for (uint32_t l : labels.labels) {
    if (l != 0) index[l] = 0;
  }
  for (uint32_t l = 1; l <= max_label; ++l) {
    if (index[l] == 0) {
      index[l] = static_cast<int32_t>(out->label_ids.size());
      out->label_ids.push_back(l);
    }
  }
  const int r_count = out->num_regions();
  const int n = static_cast<int>(images.size());
  out->num_images = n;
  out->sizes.assign(r_count, 0);
  out->strips.assign(size_t(r_count) * 3 * n, 0);
  std::vector<uint64_t> sums(size_t(r_count) * 3 * n, 0);
  const size_t pixels = labels.pixels();
  for (size_t p = 0; p < pixels; ++p) {
    if (labels.labels[p] != 0) out->sizes[index[labels.labels[p]]] += 1;
  }
  for (int i = 0; i < n; ++i) {
    const uint8_t* rgb = images[i].rgb.data();
    for (size_t p = 0; p < pixels; ++p) {
      const uint32_t l = labels.labels[p];
      if (l == 0) continue;
      uint64_t* s = &sums[size_t(index[l]) * 3 * n + 3 * i];
      s[0] += rgb[3 * p];
      s[1] += rgb[3 * p + 1];
      s[2] += rgb[3 * p + 2];
    }
  }
  out->mean_colour.assign(r_count, {0, 0, 0});
  for (int r = 0; r < r_count; ++r) {
    for (int k = 0; k < 3 * n; ++k) {
      const size_t at = size_t(r) * 3 * n + k;
      out->strips[at] = sums[at] / (255.0 * out->sizes[r]);
      out->mean_colour[r][k % 3] += out->strips[at] / n;
    }
  }
  return true;
}

LabelImage MergeLabels(const LabelImage& labels, const RegionStrips& strips,
                       const std::vector<uint32_t>& cluster_of_region) {
  uint32_t max_label = 0;
  for (uint32_t l : strips.label_ids) max_label = std::max(max_label, l);
  std::vector<uint32_t> cluster_of_label(size_t(max_label) + 1, 0);
  for (int r = 0; r < strips.num_regions(); ++r) cluster_of_label[strips.label_ids[r]] = cluster_of_region[r] + 1;
  LabelImage merged{labels.width, labels.height, std::vector<uint32_t>(labels.pixels(), 0)};
  for (size_t p = 0; p < labels.pixels(); ++p) {
    const uint32_t l = labels.labels[p];
    if (l < cluster_of_label.size()) merged.labels[p] = cluster_of_label[l];
  }
  return merged;
}

RgbImage MeanImage(std::span<const RgbImage> images) {
  RgbImage mean;
  if (images.empty()) return mean;
  mean.width = images[0].width;
  mean.height = images[0].height;
  std::vector<uint32_t> sum(images[0].rgb.size(), 0);
  for (const RgbImage& im : images) {
    for (size_t k = 0; k < sum.size(); ++k) sum[k] += im.rgb[k];
  }
  mean.rgb.resize(sum.size());
  const double n = static_cast<double>(images.size());
  for (size_t k = 0; k < sum.size(); ++k) mean.rgb[k] = static_cast<uint8_t>(std::lround(sum[k] / n));
  return mean;
}

}  // namespace matscan::segmentation
