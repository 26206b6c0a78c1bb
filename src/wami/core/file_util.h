// File helpers: whole-file reads with clear errors, and atomic writes (temp name, then rename) so that a
// failed or interrupted write never leaves a file under its final name that looks complete.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace wami {

// Reads a whole file; throws FileError naming the path when it cannot.
std::vector<char> ReadFileBytes(const std::filesystem::path& path);
std::string ReadFileText(const std::filesystem::path& path);
// At most the first `max_bytes` bytes of a file (all of a shorter one).
std::vector<char> ReadFilePrefix(const std::filesystem::path& path, std::size_t max_bytes);

// Size in bytes; throws FileError if the file is missing or not a regular file.
std::uint64_t RegularFileSize(const std::filesystem::path& path);

// A file written under a temporary name in the same folder and renamed onto `final_path` by Commit().
// If Commit() is never called (an exception, a crash of the writer) the temporary file is removed.
class AtomicFile {
 public:
  explicit AtomicFile(std::filesystem::path final_path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  // Where to write the content (for libraries that take a path, like GDAL).
  const std::filesystem::path& temp_path() const { return temp_path_; }
  const std::filesystem::path& final_path() const { return final_path_; }
  // Renames the temporary file onto the final name; throws FileError if that fails.
  void Commit();

 private:
  std::filesystem::path final_path_;
  std::filesystem::path temp_path_;
  bool committed_ = false;
};

// Writes `bytes` to `path` atomically.
void WriteFileAtomic(const std::filesystem::path& path, const void* bytes, std::size_t size);
void WriteFileAtomic(const std::filesystem::path& path, const std::string& text);

// Lower-case extension without the dot ("las" for "a/B.LAS").
std::string LowerExtension(const std::filesystem::path& path);

}  // namespace wami
