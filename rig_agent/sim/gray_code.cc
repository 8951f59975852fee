#include "rig_agent/sim/gray_code.h"

#include <cstring>
#include <opencv2/core.hpp>
#include <opencv2/structured_light/graycodepattern.hpp>
#include <stdexcept>
#include <string>

namespace matscan {

ProjectorImages MakeProjectorImages(int width, int height) {
  if (width < 2 || height < 2 || width > 4096 || height > 4096) {
    throw std::invalid_argument("projector size " + std::to_string(width) + "x" + std::to_string(height) +
                                " is outside 2..4096");
  }
  cv::structured_light::GrayCodePattern::Params params;
  params.width = width;
  params.height = height;
  cv::Ptr<cv::structured_light::GrayCodePattern> pattern = cv::structured_light::GrayCodePattern::create(params);
  std::vector<cv::Mat> gray;
  if (!pattern->generate(gray) || gray.size() != pattern->getNumberOfPatternImages()) {
    throw std::runtime_error("OpenCV GrayCodePattern::generate failed");
  }
  ProjectorImages out;
  out.width = width;
  out.height = height;
  const size_t n = static_cast<size_t>(width) * height;
  out.images.push_back(std::vector<uint8_t>(n, 0));
  out.images.push_back(std::vector<uint8_t>(n, 255));
  for (const cv::Mat& m : gray) {
    if (m.type() != CV_8UC1 || m.rows != height || m.cols != width) {
      throw std::runtime_error("OpenCV gray-code image is not " + std::to_string(width) + "x" +
                               std::to_string(height) + " 8-bit single channel");
    }
    std::vector<uint8_t> image(n);
    for (int y = 0; y < height; ++y) std::memcpy(image.data() + static_cast<size_t>(y) * width, m.ptr(y), width);
    out.images.push_back(std::move(image));
  }
  return out;
}

}  // namespace matscan
