#pragma once
// Stages 2 and 3 of the object analysis (thesis ch. 8, future work 10.2):
// from the per-view image segmentations to one segmentation of the point
// cloud, then HAC over its segments. Every point of the Dataset ends in
// exactly one segment.

#include <string>
#include <vector>

#include "analysis.pb.h"
#include "dataset.pb.h"
#include "worker/segmentation/graph_segmentation.h"
#include "worker/segmentation/hac.h"

namespace matscan::analysis {

// Method 1 (8.1.1): the image segments of all views are the nodes of a
// union-find; two image segments of different views join when they share
// points and their average colours are alike. Each point then takes the
// component holding most of its image segments.
//
// What `t` compares: an image segment's average colour is its mean linear
// RGB over its pixels and the view's light frames (ViewSegmentation). Two
// colours are alike when the Euclidean distance of their chromaticities
// (r, g, b) / (r + g + b) is below `max_chroma_distance` (t) AND the ratio
// of their brightnesses r + g + b is below `max_brightness_ratio`.
// Chromaticity is what stays put when the same surface is seen from another
// turntable angle (the shading scales all three channels); the brightness
// bound keeps a white and a black part of one hue (white and black rubber)
// apart, and is loose because shading changes between views.
struct Method1Options {
  // t: 0.02 is strict (a tenth of the distance between saturated red and
  // orange); over-merging across materials is the failure that matters
  // (thesis 4.6.1), under-merging only leaves HAC more to do.
  double max_chroma_distance = 0.02;
  double max_brightness_ratio = 1.6;
  // Sharing points: at least this many, and at least this share of the
  // smaller segment's points. A few points along a boundary, where the
  // segments of two views disagree by a pixel, are not an overlap: without
  // this two parts of one colour and different gloss would join through
  // their common edge.
  int min_shared_points = 5;
  double min_shared_fraction = 0.25;
  // Image segments with fewer mapped points than this take no part: they
  // are the slivers the smoothing leaves along edges, where the pixels mix
  // the two sides, and their points count as unsegmented in that view (they
  // go with their other views' segments, or their mesh neighbours').
  int min_segment_points = 8;
  // Dark image segments have no reliable chromaticity (a few sensor levels
  // of noise move it anywhere): when both are below this brightness
  // (r + g + b, linear) only their brightness ratio is compared.
  double dark_brightness = 0.03;
  std::string Check() const;
};

// Method 1 over the views' segmentations (one ViewSegmentation per view of
// `dataset`, in any order; views without one count as unsegmented). Throws
// std::invalid_argument naming the view whose message does not fit the
// Dataset (point_segment not parallel to point_index, a segment id beyond
// num_segments) or when options fail Check().
PointSegmentation SegmentCloudMethod1(const Dataset& dataset, const std::vector<ViewSegmentation>& views,
                                      const Method1Options& options);

// Method 2 (8.1.2): Felzenszwalb-Huttenlocher on the mesh graph (vertices =
// points, edges = triangle sides), every vertex's colour its mean over all
// its observations, display-encoded (gamma 1/2.2) to 0..255 so that k means
// what it means for an 8-bit image; the edge weight is the Euclidean
// distance of those colours. Points never observed have no edges there and
// are filled as in Method 1.
struct Method2Options {
  segmentation::GraphSegmentationOptions graph{/*k=*/20, /*min_size=*/20};
  std::string Check() const;
};
PointSegmentation SegmentCloudMethod2(const Dataset& dataset, const Method2Options& options);

// A point no view's segmentation covered (`segment[i] == kNoSegment`) takes
// the segment most of its already-segmented mesh neighbours have, growing
// outward ring by ring; a point with no segmented point in its mesh
// component gets a segment of its own. Returns the segmentation numbered
// 0..K-1 in order of the lowest point; counts what it filled.
constexpr uint32_t kNoSegment = 0xffffffffu;
PointSegmentation FinishSegmentation(const Dataset& dataset, std::vector<uint32_t> segment, const std::string& method);

// HAC on the point-cloud segments (10.2). A segment's strip is its mean
// colour over its points per (view, light) pair; the values are
// log-encoded, v = log(x / e) / log(1 / e) clamped to [0, 1] with e = 1/1024
// (the sensor's floor), so that SSD/n sees dark materials as well as bright
// ones and a brightness ratio, not a difference: linear SSD/n is blind to
// everything dark, cosine to brightness (black and white rubber of one hue
// lit alike have one strip direction).
//
// Segments are compared over the (view, light) pairs both observed, and
// only segments that observed the same views are compared at all: HAC runs
// once per set of observed views, on those views' columns, so every pair of
// segments it compares observed exactly the same pairs. A pair observed by
// one segment only makes the two incomparable (never merged): a view a
// segment was not seen in says nothing about its likeness to anything,
// counting it as agreement would merge on no evidence, and filling it
// (with 0, or the segment's own mean) dilutes or invents the distance
// (measured on the rendered shoe: zero-filled strips over all pairs merged
// polyester with faux suede at 0.99). Over-merging is the failure that
// matters; segments seen from different views are joined by Method 1's
// overlaps, not here. A segment observes a view when at least
// `min_view_share` of its points (and `min_view_points`) are mapped in it: a
// view that grazes a few of its points samples it too unevenly to stand
// for it; its columns of the views it does not observe are 0 in the strips.
struct SegmentHacOptions {
  segmentation::HacOptions hac{segmentation::Linkage::kComplete, segmentation::StripDistance::kSsd,
                               /*threshold=*/0.99};
  double min_view_share = 0.1;
  int min_view_points = 3;
  std::string Check() const;
};

// The strips HAC compares, over every (view, light) pair, 0 where the
// segment did not observe the view (exposed for the tests and the
// pictures); `observed_views`, if given, gets per segment a '0'/'1' string
// of the views it observed. Throws std::invalid_argument naming the field
// when the Dataset is inconsistent (CheckDataset) or the segmentation is not
// parallel to its points.
segmentation::HacInput SegmentStrips(const Dataset& dataset, const PointSegmentation& segments,
                                     const SegmentHacOptions& options,
                                     std::vector<std::string>* observed_views = nullptr);

// Merges the segments; returns the merged segmentation (method "hac",
// segments numbered in order of their lowest point). `hac` gets the
// clusters of the segments and the merges (cluster ids in a merge are
// local to its view-set group). Throws
// std::runtime_error with HAC's message when it refuses (too many segments).
PointSegmentation ClusterSegments(const Dataset& dataset, const PointSegmentation& segments,
                                  const SegmentHacOptions& options, segmentation::HacResult* hac = nullptr);

}  // namespace matscan::analysis
