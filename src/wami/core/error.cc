#include "wami/core/error.h"

#include <cstdio>
#include <cstdlib>

namespace wami {

FileError::FileError(const std::string& path, const std::string& problem)
    : Error(path + ": " + problem), path_(path) {}

void CheckFailed(const char* file, int line, const char* condition, const std::string& message) {
  std::fprintf(stderr, "wami: internal error (bug) at %s:%d: check failed: %s %s\n", file, line, condition,
               message.c_str());
  std::abort();
}

}  // namespace wami
