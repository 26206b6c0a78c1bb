#include "wami/core/file_util.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <limits>
#include <random>

#include "wami/core/error.h"

namespace wami {
namespace fs = std::filesystem;

std::uint64_t RegularFileSize(const fs::path& path) {
  std::error_code ec;
  const auto status = fs::status(path, ec);
  if (ec || !fs::exists(status)) throw FileError(path.string(), "no such file");
  if (fs::is_directory(status)) throw FileError(path.string(), "is a directory, not a file");
  if (!fs::is_regular_file(status)) throw FileError(path.string(), "not a regular file");
  const auto size = fs::file_size(path, ec);
  if (ec) throw FileError(path.string(), "cannot read its size: " + ec.message());
  return size;
}

std::vector<char> ReadFileBytes(const fs::path& path) {
  return ReadFilePrefix(path, std::numeric_limits<std::size_t>::max());
}

std::vector<char> ReadFilePrefix(const fs::path& path, std::size_t max_bytes) {
  const std::uint64_t size = std::min<std::uint64_t>(RegularFileSize(path), max_bytes);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FileError(path.string(), std::string("cannot open: ") + std::strerror(errno));
  std::vector<char> bytes(size);
  if (size > 0 && !in.read(bytes.data(), static_cast<std::streamsize>(size))) {
    throw FileError(path.string(), "read failed");
  }
  return bytes;
}

std::string ReadFileText(const fs::path& path) {
  const auto bytes = ReadFileBytes(path);
  return std::string(bytes.begin(), bytes.end());
}

namespace {
std::string UniqueSuffix() {
  static std::atomic<unsigned> counter{0};  // only makes names unique; holds no program state
  return ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter.fetch_add(1));
}
}  // namespace

AtomicFile::AtomicFile(fs::path final_path) : final_path_(std::move(final_path)) {
  // Keep the real extension last: libraries such as GDAL pick a driver by extension.
  temp_path_ = final_path_;
  temp_path_.replace_filename("." + final_path_.stem().string() + UniqueSuffix() +
                              final_path_.extension().string());
}

AtomicFile::~AtomicFile() {
  if (!committed_) {
    std::error_code ec;
    fs::remove(temp_path_, ec);
  }
}

void AtomicFile::Commit() {
  std::error_code ec;
  fs::rename(temp_path_, final_path_, ec);
  if (ec) throw FileError(final_path_.string(), "cannot move the finished file into place: " + ec.message());
  committed_ = true;
}

void WriteFileAtomic(const fs::path& path, const void* bytes, std::size_t size) {
  AtomicFile file(path);
  {
    std::ofstream out(file.temp_path(), std::ios::binary | std::ios::trunc);
    if (!out) throw FileError(path.string(), std::string("cannot create: ") + std::strerror(errno));
    out.write(static_cast<const char*>(bytes), static_cast<std::streamsize>(size));
    out.flush();
    if (!out) throw FileError(path.string(), "write failed (disk full?)");
  }
  file.Commit();
}

void WriteFileAtomic(const fs::path& path, const std::string& text) {
  WriteFileAtomic(path, text.data(), text.size());
}

std::string LowerExtension(const fs::path& path) {
  std::string ext = path.extension().string();
  if (!ext.empty() && ext[0] == '.') ext.erase(0, 1);
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext;
}

}  // namespace wami
