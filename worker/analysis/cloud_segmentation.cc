#include "worker/analysis/cloud_segmentation.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <numeric>
#include <stdexcept>
#include <map>
#include <unordered_map>

#include "worker/geometry/dataset_views.h"
#include "worker/segmentation/union_find.h"

namespace matscan::analysis {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

uint32_t NumPoints(const Dataset& d) { return static_cast<uint32_t>(d.points_size() / 3); }

// The mesh's neighbours of every point (triangle sides), CSR.
struct Adjacency {
  std::vector<uint32_t> offset, neighbour;
};
Adjacency MeshAdjacency(const Dataset& d) {
  const uint32_t n = NumPoints(d);
  Adjacency a;
  a.offset.assign(n + 1, 0);
  for (int t = 0; t + 2 < d.triangles_size(); t += 3) {
    for (int k = 0; k < 3; ++k) {
      ++a.offset[d.triangles(t + k) + 1];
      ++a.offset[d.triangles(t + (k + 1) % 3) + 1];
    }
  }
  std::partial_sum(a.offset.begin(), a.offset.end(), a.offset.begin());
  a.neighbour.resize(a.offset[n]);
  std::vector<uint32_t> fill(a.offset.begin(), a.offset.end() - 1);
  for (int t = 0; t + 2 < d.triangles_size(); t += 3) {
    for (int k = 0; k < 3; ++k) {
      const uint32_t i = d.triangles(t + k), j = d.triangles(t + (k + 1) % 3);
      a.neighbour[fill[i]++] = j;
      a.neighbour[fill[j]++] = i;
    }
  }
  return a;
}

using segmentation::UnionFind;

}  // namespace

std::string Method1Options::Check() const {
  if (!(max_chroma_distance >= 0)) return "max_chroma_distance must be >= 0";
  if (!(max_brightness_ratio >= 1)) return "max_brightness_ratio must be >= 1";
  if (min_shared_points < 1) return "min_shared_points must be >= 1";
  if (min_segment_points < 1) return "min_segment_points must be >= 1";
  if (!(min_shared_fraction >= 0 && min_shared_fraction <= 1)) return "min_shared_fraction must be in [0, 1]";
  if (!(dark_brightness >= 0)) return "dark_brightness must be >= 0";
  return "";
}

std::string Method2Options::Check() const { return graph.Check(); }

std::string SegmentHacOptions::Check() const {
  if (std::string e = hac.Check(); !e.empty()) return "hac: " + e;
  if (!(min_view_share >= 0 && min_view_share <= 1)) return "min_view_share must be in [0, 1]";
  if (min_view_points < 1) return "min_view_points must be >= 1";
  return "";
}

PointSegmentation FinishSegmentation(const Dataset& d, std::vector<uint32_t> segment, const std::string& method) {
  const uint32_t n = NumPoints(d);
  if (segment.size() != n) throw std::invalid_argument("segmentation: one segment per point expected");
  PointSegmentation out;
  out.set_method(method);
  // Multi-source growth over the mesh: each ring of unsegmented points next
  // to segmented ones takes its neighbours' most common segment (ties: the
  // lowest id), decided on the previous ring only so the order of points
  // does not matter.
  const Adjacency adj = MeshAdjacency(d);
  std::vector<uint32_t> frontier;
  for (uint32_t i = 0; i < n; ++i) {
    if (segment[i] != kNoSegment) continue;
    for (uint32_t k = adj.offset[i]; k < adj.offset[i + 1]; ++k) {
      if (segment[adj.neighbour[k]] != kNoSegment) {
        frontier.push_back(i);
        break;
      }
    }
  }
  uint32_t filled = 0;
  std::vector<std::pair<uint32_t, uint32_t>> decided;
  std::vector<uint32_t> votes;
  while (!frontier.empty()) {
    decided.clear();
    for (uint32_t i : frontier) {
      votes.clear();
      for (uint32_t k = adj.offset[i]; k < adj.offset[i + 1]; ++k) {
        const uint32_t s = segment[adj.neighbour[k]];
        if (s != kNoSegment) votes.push_back(s);
      }
      std::sort(votes.begin(), votes.end());
      uint32_t best = kNoSegment, best_count = 0;
      for (size_t a = 0; a < votes.size();) {
        size_t b = a;
        while (b < votes.size() && votes[b] == votes[a]) ++b;
        if (b - a > best_count) best = votes[a], best_count = static_cast<uint32_t>(b - a);
        a = b;
      }
      decided.emplace_back(i, best);
    }
    std::vector<uint32_t> next;
    for (const auto& [i, s] : decided) segment[i] = s;
    filled += static_cast<uint32_t>(decided.size());
    for (const auto& [i, s] : decided) {
      for (uint32_t k = adj.offset[i]; k < adj.offset[i + 1]; ++k) {
        const uint32_t j = adj.neighbour[k];
        if (segment[j] == kNoSegment) {
          segment[j] = kNoSegment - 1;  // queued
          next.push_back(j);
        }
      }
    }
    for (uint32_t j : next) segment[j] = kNoSegment;
    frontier = std::move(next);
  }
  // Renumber 0..K-1 by lowest point; the rest alone.
  std::unordered_map<uint32_t, uint32_t> id;
  uint32_t alone = 0, count = 0;
  out.mutable_point_segment()->Resize(static_cast<int>(n), 0);
  for (uint32_t i = 0; i < n; ++i) {
    uint32_t s;
    if (segment[i] == kNoSegment) {
      s = count++;
      ++alone;
    } else {
      auto [it, fresh] = id.emplace(segment[i], count);
      if (fresh) ++count;
      s = it->second;
    }
    out.set_point_segment(static_cast<int>(i), s);
  }
  out.set_num_segments(count);
  out.set_unseen_points_filled(filled);
  out.set_unseen_points_alone(alone);
  return out;
}

PointSegmentation SegmentCloudMethod1(const Dataset& d, const std::vector<ViewSegmentation>& views,
                                      const Method1Options& options) {
  const auto t0 = Clock::now();
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("method 1 options: " + e);
  geometry::CheckDataset(d);
  const uint32_t n = NumPoints(d);
  // Node numbering: image segment s (1..) of view message k is base[k] + s - 1.
  std::vector<uint32_t> base(views.size() + 1, 0);
  std::vector<char> seen_view(d.views_size(), 0);
  for (size_t k = 0; k < views.size(); ++k) {
    const ViewSegmentation& v = views[k];
    const std::string name = "view segmentation of view " + std::to_string(v.view());
    if (v.view() >= static_cast<uint32_t>(d.views_size())) throw std::invalid_argument(name + ": no such view");
    if (seen_view[v.view()]) throw std::invalid_argument(name + ": given twice");
    seen_view[v.view()] = 1;
    if (v.point_segment_size() != d.views(static_cast<int>(v.view())).point_index_size()) {
      throw std::invalid_argument(name + ": point_segment is not parallel to the view's point_index");
    }
    if (v.segment_pixels_size() != static_cast<int>(v.num_segments()) ||
        v.segment_rgb_size() != 3 * static_cast<int>(v.num_segments())) {
      throw std::invalid_argument(name + ": segment_pixels / segment_rgb do not hold num_segments entries");
    }
    for (uint32_t s : v.point_segment()) {
      if (s > v.num_segments()) throw std::invalid_argument(name + ": point_segment " + std::to_string(s) + " beyond num_segments");
    }
    base[k + 1] = base[k] + v.num_segments();
  }
  const uint32_t nodes = base.back();
  // Mapped points per image segment; the slivers take no part.
  std::vector<uint32_t> mapped(nodes, 0);
  for (size_t k = 0; k < views.size(); ++k) {
    for (uint32_t s : views[k].point_segment()) {
      if (s > 0) ++mapped[base[k] + s - 1];
    }
  }
  auto takes_part = [&](size_t k, uint32_t s) {
    return s > 0 && mapped[base[k] + s - 1] >= static_cast<uint32_t>(options.min_segment_points);
  };
  // Each point's image segments, CSR by point.
  std::vector<uint32_t> count_of(n + 1, 0);
  for (size_t k = 0; k < views.size(); ++k) {
    const CameraView& cv = d.views(static_cast<int>(views[k].view()));
    for (int j = 0; j < cv.point_index_size(); ++j) {
      if (takes_part(k, views[k].point_segment(j))) ++count_of[cv.point_index(j) + 1];
    }
  }
  std::partial_sum(count_of.begin(), count_of.end(), count_of.begin());
  std::vector<uint32_t> of_point(count_of[n]);
  std::vector<uint32_t> node_points(nodes, 0);
  {
    std::vector<uint32_t> fill(count_of.begin(), count_of.end() - 1);
    for (size_t k = 0; k < views.size(); ++k) {
      const CameraView& cv = d.views(static_cast<int>(views[k].view()));
      for (int j = 0; j < cv.point_index_size(); ++j) {
        const uint32_t s = views[k].point_segment(j);
        if (!takes_part(k, s)) continue;
        const uint32_t node = base[k] + s - 1;
        of_point[fill[cv.point_index(j)]++] = node;
        ++node_points[node];
      }
    }
  }
  // Shared points of every pair of nodes.
  std::unordered_map<uint64_t, uint32_t> shared;
  for (uint32_t i = 0; i < n; ++i) {
    for (uint32_t a = count_of[i]; a < count_of[i + 1]; ++a) {
      for (uint32_t b = a + 1; b < count_of[i + 1]; ++b) {
        uint32_t x = of_point[a], y = of_point[b];
        if (x > y) std::swap(x, y);
        ++shared[(uint64_t{x} << 32) | y];
      }
    }
  }
  // Colours of the nodes: brightness and chromaticity.
  std::vector<std::array<double, 3>> rgb(nodes);
  for (size_t k = 0; k < views.size(); ++k) {
    for (uint32_t s = 0; s < views[k].num_segments(); ++s) {
      for (int c = 0; c < 3; ++c) rgb[base[k] + s][c] = views[k].segment_rgb(static_cast<int>(3 * s + c));
    }
  }
  auto alike = [&](const std::array<double, 3>& x, const std::array<double, 3>& y) {
    const double bx = x[0] + x[1] + x[2], by = y[0] + y[1] + y[2];
    if (!(bx > 0) || !(by > 0)) return bx <= 0 && by <= 0;
    if (std::max(bx, by) / std::min(bx, by) >= options.max_brightness_ratio) return false;
    if (bx < options.dark_brightness && by < options.dark_brightness) return true;
    double d2 = 0;
    for (int c = 0; c < 3; ++c) d2 += (x[c] / bx - y[c] / by) * (x[c] / bx - y[c] / by);
    return std::sqrt(d2) < options.max_chroma_distance;
  };
  struct Pair {
    uint32_t a, b;
    double distance;
  };
  std::vector<Pair> pairs;
  for (const auto& [key, count] : shared) {
    const uint32_t a = static_cast<uint32_t>(key >> 32), b = static_cast<uint32_t>(key & 0xffffffffu);
    const double need = std::max<double>(options.min_shared_points,
                                         options.min_shared_fraction * std::min(node_points[a], node_points[b]));
    if (count < need || !alike(rgb[a], rgb[b])) continue;
    const double ba = rgb[a][0] + rgb[a][1] + rgb[a][2], bb = rgb[b][0] + rgb[b][1] + rgb[b][2];
    double d2 = 0;
    for (int c = 0; c < 3; ++c) d2 += (rgb[a][c] / ba - rgb[b][c] / bb) * (rgb[a][c] / ba - rgb[b][c] / bb);
    pairs.push_back({a, b, d2 + std::pow(std::log(ba / bb), 2) * 1e-4});
  }
  // Closest pairs first; a join must also keep the two components' mean
  // colours (point-weighted) alike, so a chain of small steps cannot walk
  // from one material to another.
  std::sort(pairs.begin(), pairs.end(), [](const Pair& x, const Pair& y) {
    return x.distance != y.distance ? x.distance < y.distance : (x.a != y.a ? x.a < y.a : x.b < y.b);
  });
  UnionFind uf(nodes);
  std::vector<std::array<double, 3>> sum(nodes);
  std::vector<double> weight(nodes);
  for (uint32_t v = 0; v < nodes; ++v) {
    weight[v] = std::max<uint32_t>(1, node_points[v]);
    for (int c = 0; c < 3; ++c) sum[v][c] = rgb[v][c] * weight[v];
  }
  auto mean = [&](uint32_t r) {
    return std::array<double, 3>{sum[r][0] / weight[r], sum[r][1] / weight[r], sum[r][2] / weight[r]};
  };
  for (const Pair& p : pairs) {
    const uint32_t ra = uf.Find(p.a), rb = uf.Find(p.b);
    if (ra == rb || !alike(mean(ra), mean(rb))) continue;
    const uint32_t root = std::min(ra, rb), other = std::max(ra, rb);
    uf.parent[other] = root;
    for (int c = 0; c < 3; ++c) sum[root][c] += sum[other][c];
    weight[root] += weight[other];
  }
  // Each point: the component holding most of its image segments; ties to
  // the component with more points, then the lower id.
  std::vector<uint32_t> component_points(nodes, 0);
  for (uint32_t v = 0; v < nodes; ++v) component_points[uf.Find(v)] += node_points[v];
  std::vector<uint32_t> segment(n, kNoSegment);
  std::vector<uint32_t> roots;
  for (uint32_t i = 0; i < n; ++i) {
    roots.clear();
    for (uint32_t a = count_of[i]; a < count_of[i + 1]; ++a) roots.push_back(uf.Find(of_point[a]));
    if (roots.empty()) continue;
    std::sort(roots.begin(), roots.end());
    uint32_t best = roots[0], best_count = 0;
    for (size_t a = 0; a < roots.size();) {
      size_t b = a;
      while (b < roots.size() && roots[b] == roots[a]) ++b;
      const uint32_t c = static_cast<uint32_t>(b - a);
      if (c > best_count || (c == best_count && component_points[roots[a]] > component_points[best])) {
        best = roots[a];
        best_count = c;
      }
      a = b;
    }
    segment[i] = best;
  }
  PointSegmentation out = FinishSegmentation(d, std::move(segment), "image-segments");
  out.set_seconds(Since(t0));
  return out;
}

PointSegmentation SegmentCloudMethod2(const Dataset& d, const Method2Options& options) {
  const auto t0 = Clock::now();
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("method 2 options: " + e);
  geometry::CheckDataset(d);
  const uint32_t n = NumPoints(d);
  std::vector<double> sum(3 * static_cast<size_t>(n), 0.0);
  std::vector<uint32_t> count(n, 0);
  for (const CameraView& view : d.views()) {
    for (const ColorObservations& c : view.color_observations()) {
      for (int j = 0; j < view.point_index_size(); ++j) {
        const uint32_t i = view.point_index(j);
        for (int k = 0; k < 3; ++k) sum[3 * i + k] += c.rgb(3 * j + k);
        ++count[i];
      }
    }
  }
  std::vector<std::array<float, 3>> colour(n);
  for (uint32_t i = 0; i < n; ++i) {
    for (int k = 0; k < 3; ++k) {
      const double lin = count[i] ? std::clamp(sum[3 * i + k] / count[i], 0.0, 1.0) : 0.0;
      colour[i][k] = static_cast<float>(255 * std::pow(lin, 1 / 2.2));
    }
  }
  std::vector<segmentation::GraphEdge> edges;
  edges.reserve(static_cast<size_t>(d.triangles_size()));
  for (int t = 0; t + 2 < d.triangles_size(); t += 3) {
    for (int k = 0; k < 3; ++k) {
      uint32_t a = d.triangles(t + k), b = d.triangles(t + (k + 1) % 3);
      if (a > b) std::swap(a, b);
      if (a == b || !count[a] || !count[b]) continue;
      float w2 = 0;
      for (int c = 0; c < 3; ++c) w2 += (colour[a][c] - colour[b][c]) * (colour[a][c] - colour[b][c]);
      edges.push_back({a, b, std::sqrt(w2)});
    }
  }
  // Each triangle side once (a side is shared by two triangles).
  std::sort(edges.begin(), edges.end(), [](const auto& x, const auto& y) { return x.a != y.a ? x.a < y.a : x.b < y.b; });
  edges.erase(std::unique(edges.begin(), edges.end(), [](const auto& x, const auto& y) { return x.a == y.a && x.b == y.b; }),
              edges.end());
  const segmentation::GraphPartition part = segmentation::SegmentGraph(n, edges, options.graph);
  std::vector<uint32_t> segment(n);
  for (uint32_t i = 0; i < n; ++i) segment[i] = count[i] ? part.component[i] : kNoSegment;
  PointSegmentation out = FinishSegmentation(d, std::move(segment), "mesh-graph");
  out.set_seconds(Since(t0));
  return out;
}

segmentation::HacInput SegmentStrips(const Dataset& d, const PointSegmentation& segments,
                                     const SegmentHacOptions& options, std::vector<std::string>* observed_views) {
  geometry::CheckDataset(d);  // its point_index and colour arrays are indexed below
  const uint32_t n = NumPoints(d);
  if (segments.point_segment_size() != static_cast<int>(n)) {
    throw std::invalid_argument("point segmentation: point_segment is not parallel to the points");
  }
  const uint32_t k = segments.num_segments();
  int pairs = 0;
  for (const CameraView& v : d.views()) pairs += v.light_positions_size();
  segmentation::HacInput in;
  in.num_regions = static_cast<int>(k);
  in.dims = 3 * pairs;
  in.channels = 3;
  in.strips.assign(static_cast<size_t>(k) * in.dims, 0.0);
  in.sizes.assign(k, 0.0);
  for (uint32_t s : segments.point_segment()) {
    if (s >= k) throw std::invalid_argument("point segmentation: a point_segment is beyond num_segments");
    in.sizes[s] += 1;
  }
  constexpr double kFloor = 1.0 / 1024;
  const double scale = 1 / std::log(1 / kFloor);
  std::vector<double> sum;
  std::vector<uint32_t> seen;
  int column = 0;
  if (observed_views) observed_views->assign(k, std::string(d.views_size(), '0'));
  for (int vi = 0; vi < d.views_size(); ++vi) {
    const CameraView& view = d.views(vi);
    seen.assign(k, 0);
    for (int j = 0; j < view.point_index_size(); ++j) ++seen[segments.point_segment(static_cast<int>(view.point_index(j)))];
    auto observed = [&](uint32_t s) {
      return seen[s] >= static_cast<uint32_t>(options.min_view_points) && seen[s] >= options.min_view_share * in.sizes[s];
    };
    if (observed_views) {
      for (uint32_t s = 0; s < k; ++s) (*observed_views)[s][vi] = observed(s) ? '1' : '0';
    }
    for (const ColorObservations& c : view.color_observations()) {
      sum.assign(3 * static_cast<size_t>(k), 0.0);
      for (int j = 0; j < view.point_index_size(); ++j) {
        const uint32_t s = segments.point_segment(static_cast<int>(view.point_index(j)));
        for (int ch = 0; ch < 3; ++ch) sum[3 * s + ch] += c.rgb(3 * j + ch);
      }
      for (uint32_t s = 0; s < k; ++s) {
        if (!observed(s)) continue;  // not observed in this view: 0, see the header
        for (int ch = 0; ch < 3; ++ch) {
          const double x = sum[3 * s + ch] / seen[s];
          in.strips[static_cast<size_t>(s) * in.dims + 3 * column + ch] =
              std::clamp(std::log(std::max(x, kFloor) / kFloor) * scale, 0.0, 1.0);
        }
      }
      ++column;
    }
  }
  for (double& s : in.sizes) s = std::max(s, 1.0);
  return in;
}

PointSegmentation ClusterSegments(const Dataset& d, const PointSegmentation& segments, const SegmentHacOptions& options,
                                  segmentation::HacResult* hac) {
  const auto t0 = Clock::now();
  if (std::string e = options.Check(); !e.empty()) throw std::invalid_argument("segment HAC options: " + e);
  std::vector<std::string> observed;
  const segmentation::HacInput all = SegmentStrips(d, segments, options, &observed);
  // One HAC per set of observed views, on the columns of those views only:
  // within a group every pair of segments observed exactly the same (view,
  // light) pairs. Segments observed nowhere stay as they are.
  std::map<std::string, std::vector<uint32_t>> groups;
  for (int s = 0; s < all.num_regions; ++s) {
    if (observed[s].find('1') != std::string::npos) groups[observed[s]].push_back(static_cast<uint32_t>(s));
  }
  std::vector<uint32_t> cluster(all.num_regions, kNoSegment);
  uint32_t next = 0;
  segmentation::HacResult result;
  result.status = segmentation::HacStatus::kOk;
  std::vector<int> columns;
  for (const auto& [views, members] : groups) {
    columns.clear();
    int column = 0;
    for (int vi = 0; vi < d.views_size(); ++vi) {
      for (int l = 0; l < d.views(vi).light_positions_size(); ++l, ++column) {
        if (views[vi] == '1') {
          for (int ch = 0; ch < 3; ++ch) columns.push_back(3 * column + ch);
        }
      }
    }
    segmentation::HacInput in;
    in.num_regions = static_cast<int>(members.size());
    in.dims = static_cast<int>(columns.size());
    in.channels = 3;
    for (uint32_t s : members) {
      for (int c : columns) in.strips.push_back(all.strips[static_cast<size_t>(s) * all.dims + c]);
      in.sizes.push_back(all.sizes[s]);
    }
    segmentation::HacResult group = segmentation::ClusterRegions(in, options.hac);
    if (!group.ok()) throw std::runtime_error("HAC of the point-cloud segments: " + group.message);
    for (size_t m = 0; m < members.size(); ++m) cluster[members[m]] = next + group.cluster_of_region[m];
    next += group.num_clusters;
    result.seconds += group.seconds;
    for (const segmentation::HacMerge& merge : group.merges) result.merges.push_back(merge);  // ids local to the group
  }
  for (int s = 0; s < all.num_regions; ++s) {
    if (cluster[s] == kNoSegment) cluster[s] = next++;
  }
  result.cluster_of_region = cluster;
  result.num_clusters = next;
  std::vector<uint32_t> segment(segments.point_segment_size());
  for (int i = 0; i < segments.point_segment_size(); ++i) segment[i] = cluster[segments.point_segment(i)];
  PointSegmentation out = FinishSegmentation(d, std::move(segment), "hac");
  out.set_unseen_points_filled(segments.unseen_points_filled());
  out.set_unseen_points_alone(segments.unseen_points_alone());
  out.set_seconds(Since(t0));
  if (hac) *hac = std::move(result);
  return out;
}

}  // namespace matscan::analysis
