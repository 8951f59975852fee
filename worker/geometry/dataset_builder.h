#pragma once
// From a capture directory to the capture Dataset of thesis Figure 7-1: per
// view, decode the gray code and triangulate; fuse the views in the object
// frame; normals and mesh; for every view the visible points, their pixels
// and their colours under each light.

#include <string>
#include <vector>

#include "capture.pb.h"
#include "dataset.pb.h"
#include "worker/geometry/fusion.h"
#include "worker/geometry/structured_light.h"
#include "worker/geometry/surface.h"
#include "worker/geometry/visibility.h"

namespace matscan::geometry {

struct DatasetOptions {
  DecodeOptions decode;
  TriangulationOptions triangulation;
  FusionOptions fusion;
  SurfaceOptions surface;
  VisibilityOptions visibility;
  // Points closer than this to the table's surface (the plane through
  // turntable_center normal to the axis), or below it, are the table, not the
  // object: dropped. Metres; 0 keeps them.
  double min_height = 0.002;
  // Statistical outlier removal of the fused cloud (InlierMask): neighbours
  // and the threshold in standard deviations; 0 neighbours turns it off.
  int outlier_neighbours = 16;
  double outlier_std_devs = 2.5;
  // Check every frame's SHA-256 against the manifest.
  bool verify_checksums = true;
  // Threads for the views and the surface (0 = one per core; a worker's task
  // uses 1: its slots are its parallelism). surface.threads, if set, wins.
  int threads = 0;
  std::string Check() const;
};

struct DatasetReport {
  struct View {
    double angle_deg = 0;
    size_t decoded_pixels = 0;
    size_t points = 0;
    size_t visible = 0;
  };
  std::vector<View> views;
  size_t fused_points = 0;
  size_t outliers = 0;  // removed from the fused cloud
  size_t triangles = 0;
  // decode: the views (frames loaded, gray code, triangulation), wall time;
  // read: of it, the time the view workers spent reading, verifying and
  // decoding PNGs, summed over the workers (BuildDataset only); total:
  // everything.
  double read_seconds = 0, decode_seconds = 0, surface_seconds = 0, visibility_seconds = 0, total_seconds = 0;
};

// The manifest of a capture directory (capture.txtpb). Throws
// std::runtime_error naming the directory when it is missing or unreadable.
CaptureManifest ReadCaptureManifest(const std::string& capture_dir);

// Builds the Dataset. Throws std::runtime_error with a one-line message
// naming the capture and the problem: not complete (in progress or aborted,
// with the device's reason), not a turntable capture, a missing, corrupt or
// altered frame, a frame of another size, no 3D points. Frames are read as
// the views need them (one view in flight per core; light frames kept for
// the colours), not all at once.
Dataset BuildDataset(const std::string& capture_dir, const DatasetOptions& options,
                     DatasetReport* report = nullptr);

// Builds the Dataset from a manifest and its frames already in memory
// (`frames[i]` is the PNG of manifest.frames(i)).
Dataset BuildDatasetFromFrames(const CaptureManifest& manifest, const std::vector<image::Image>& frames,
                               const DatasetOptions& options, DatasetReport* report = nullptr);

}  // namespace matscan::geometry
