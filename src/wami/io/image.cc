#include "wami/io/image.h"

#include <cstring>
#include <opencv2/imgcodecs.hpp>

#include "wami/core/error.h"
#include "wami/core/file_util.h"

namespace wami {

namespace {
ImageHeader CheckBytes(const std::string& where, const std::vector<char>& b) {
  auto u = [&](std::size_t i) { return static_cast<unsigned char>(b[i]); };
  const std::size_t n = b.size();
  if (n >= 3 && u(0) == 0xFF && u(1) == 0xD8 && u(2) == 0xFF) {
    // The EOI marker must end the data (a few bytes of padding are tolerated).
    bool eoi = false;
    for (std::size_t i = n >= 2 ? n - 2 : 0, k = 0; i > 2 && k < 64; --i, ++k)
      if (u(i) == 0xFF && u(i + 1) == 0xD9) {
        eoi = true;
        break;
      }
    if (!eoi) throw FileError(where, "truncated JPEG (no end-of-image marker)");
    return {"jpeg"};
  }
  static const unsigned char png[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  if (n >= 8 && std::memcmp(b.data(), png, 8) == 0) {
    if (n < 20 || std::memcmp(&b[n - 8], "IEND", 4) != 0) throw FileError(where, "truncated PNG (no IEND chunk at the end)");
    return {"png"};
  }
  if (n >= 4 && (std::memcmp(b.data(), "II*\0", 4) == 0 || std::memcmp(b.data(), "MM\0*", 4) == 0)) return {"tiff"};
  if (n >= 2 && b[0] == 'P' && b[1] >= '1' && b[1] <= '6') return {"pnm"};
  if (n >= 2 && b[0] == 'B' && b[1] == 'M') return {"bmp"};
  throw FileError(where, "not an image file OpenCV reads (unknown magic)");
}
}  // namespace

cv::Mat ReadImage(const std::filesystem::path& path, ImageHeader* header) {
  const std::string where = path.string();
  const std::vector<char> bytes = ReadFileBytes(path);
  const ImageHeader checked = CheckBytes(where, bytes);
  if (header) *header = checked;
  cv::Mat image;
  try {
    image = cv::imdecode(cv::Mat(1, int(bytes.size()), CV_8U, const_cast<char*>(bytes.data())), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw FileError(where, std::string("cannot decode image: ") + e.what());
  }
  if (image.empty()) throw FileError(where, "cannot decode image (corrupt or unsupported)");
  const int depth = image.depth();
  if (depth != CV_8U && depth != CV_16U && depth != CV_32F)
    throw FileError(where, "unsupported pixel depth (8-bit, 16-bit or float images are read)");
  return image;
}

void WriteImage(const std::filesystem::path& path, const cv::Mat& image) {
  const std::string ext = LowerExtension(path);
  if (image.empty()) throw FileError(path.string(), "cannot write an empty image");
  std::vector<unsigned char> buffer;
  bool ok = false;
  try {
    ok = cv::imencode("." + ext, image, buffer);
  } catch (const cv::Exception& e) {
    throw FileError(path.string(), std::string("cannot encode image: ") + e.what());
  }
  if (!ok) throw FileError(path.string(), "cannot encode image as '" + ext + "'");
  WriteFileAtomic(path, buffer.data(), buffer.size());
}

}  // namespace wami
