#pragma once
// Stage 1 of the object analysis (thesis 8.1, Figs. 8-4 - 8-6): one view's
// light frames as an image stack, restricted to the object's pixels, cut by
// the image-stack segmentation (worker/segmentation/image_segmentation.h).
// One call per view: the job system runs it as a task.

#include <string>
#include <vector>

#include "analysis.pb.h"
#include "capture.pb.h"
#include "dataset.pb.h"
#include "worker/image/png.h"
#include "worker/segmentation/image.h"
#include "worker/segmentation/image_segmentation.h"

namespace matscan::analysis {

struct ViewSegmentationOptions {
  // The stack segmentation (k, sigma, min_size, metric...). Its defaults are
  // the strict ones of `matscan segment`.
  segmentation::StackSegmentationOptions stack;
  // The object's pixels are those its mapped points are sampled from (the
  // four around each sub-pixel position), grown by this many pixels
  // (Chebyshev distance) so the object's outline is inside the mask; the
  // turntable and the background beyond are not the object.
  int mask_dilation = 2;
  std::string Check() const;
};

// The object's pixels in a view: width x height, nonzero where a mapped
// point's colour is sampled, dilated by `dilation` pixels.
segmentation::Mask ObjectMask(const CameraView& view, int width, int height, int dilation);

// A camera frame as the 8-bit RGB the segmentation reads (16-bit frames keep
// their high byte).
segmentation::RgbImage ToRgb8(const image::Image& frame);

// What SegmentView gives besides the message: the label image (for the
// pictures) and the mean of the stack (their background).
struct ViewSegmentationImages {
  segmentation::LabelImage labels;
  segmentation::RgbImage mean;
};

// Segments view `view_index` of `dataset` from its light frames (in the
// order of the view's lights, all of the camera's size). Throws
// std::invalid_argument naming the view when there are no frames, the frames
// differ in size from each other or from the calibration's camera, or the
// options fail Check(). A view without mapped points gives no segments.
ViewSegmentation SegmentView(const Dataset& dataset, int view_index, const std::vector<segmentation::RgbImage>& frames,
                             const ViewSegmentationOptions& options, ViewSegmentationImages* images = nullptr);

// The same from what one view's task carries: its CameraView (the mapped
// points and their pixels, not the whole Dataset), its number and the
// camera's size.
ViewSegmentation SegmentView(const CameraView& view, uint32_t view_index, int width, int height,
                             const std::vector<segmentation::RgbImage>& frames, const ViewSegmentationOptions& options,
                             ViewSegmentationImages* images = nullptr);

// The light frames of every view of a capture directory, in the Dataset's
// view order (ascending view number) and the view's light order, verified
// against their checksums and decoded. `view` selects one view (-1 = all).
// Throws std::runtime_error naming the file: missing, altered, undecodable.
std::vector<segmentation::RgbImage> ReadViewLightFrames(const std::string& capture_dir,
                                                        const CaptureManifest& manifest, int view);

// The file names of view `view`'s light frames (the Dataset's view order),
// in the order ReadViewLightFrames reads them; empty for a view the capture
// does not have.
std::vector<std::string> ViewLightFrameFiles(const CaptureManifest& manifest, int view);

// Checks that `dataset` was made from `manifest`'s capture: same object,
// same camera, the same views at the same angles with as many lights.
// Throws std::invalid_argument naming the field that differs.
void CheckDatasetMatchesCapture(const Dataset& dataset, const CaptureManifest& manifest);

}  // namespace matscan::analysis
