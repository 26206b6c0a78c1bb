// Frames and pictures: 8- or 16-bit, 1, 3 or 4 channels, through OpenCV (BGR channel order in memory,
// as OpenCV keeps it). Reading checks the container first (JPEG end marker, PNG end chunk) because
// the decoders fill a truncated file with grey without failing.
#pragma once

#include <filesystem>
#include <opencv2/core.hpp>

namespace wami {

struct ImageHeader {
  std::string format;  // "jpeg", "png", "tiff", "pnm", "bmp"
};

// Throws FileError naming the file: missing, not an image, truncated, or undecodable. `header`, when
// given, receives the container format.
cv::Mat ReadImage(const std::filesystem::path& path, ImageHeader* header = nullptr);
// Encodes by extension (png, tif/tiff, jpg/jpeg, pgm/ppm, bmp) and writes atomically.
void WriteImage(const std::filesystem::path& path, const cv::Mat& image);


}  // namespace wami
