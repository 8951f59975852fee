#pragma once
// What an operator looks at to trust a material map: the PLY of
// ARCHITECTURE.md "Files" (x y z nx ny nz red green blue region material,
// one `comment material <id> <name>` per material id, 0 = unknown), coloured
// by material, and one picture per view with the regions drawn in their
// material's colour over the image and a legend. OpenCV stays in the .cc.

#include <array>
#include <cstdint>
#include <map>
#include <string>

#include "analysis.pb.h"
#include "dataset.pb.h"
#include "worker/geometry/ply.h"
#include "worker/segmentation/image.h"

namespace matscan::analysis {

// The display colour of a material id: 0 (unknown) grey, the others a
// fixed, well-separated palette.
std::array<uint8_t, 3> MaterialColour(uint32_t material_id);

// The map's cloud: the Dataset's points, normals and faces, each vertex its
// region and material and coloured by the material. Throws
// std::invalid_argument when the map does not fit the Dataset.
geometry::PlyCloud CloudOfMap(const Dataset& dataset, const MaterialMap& map);

// Every region's material id per point (0 = unknown).
std::vector<uint32_t> PointMaterials(const MaterialMap& map);

// The map's material names by id; 0 is "unknown".
std::map<uint32_t, std::string> MaterialNames(const MaterialMap& map);

// The picture of one view: the view's image (`background`, e.g. the mean of
// its light frames, brightened for display) with every mapped point's
// pixel, and the pixels of its image segment (`labels`, optional: 0 size
// for none) that most of the segment's points share, in its region's
// material colour half-transparently, region outlines in black, and a legend
// (material colour, name, share of the view's points) on the right.
segmentation::RgbImage ViewPicture(const Dataset& dataset, const MaterialMap& map, int view,
                                   const segmentation::RgbImage& background, const segmentation::LabelImage& labels);

// The thesis's Figs. 8-4 - 8-6 for one view: the original (mean) image, the
// single-image segmentation and the stack segmentation with the mean,
// median and max metrics, side by side, regions in random colours.
segmentation::RgbImage SegmentationFigure(const std::vector<segmentation::RgbImage>& frames,
                                          const segmentation::Mask& mask);

}  // namespace matscan::analysis
