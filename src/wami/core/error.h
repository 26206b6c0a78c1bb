// Error types shared by every module.
//
// Convention: CHECK-style assertions (WAMI_CHECK) are for programming bugs; the exceptions below are for
// bad input and are caught by the `wami` binary, which prints their message on one line and exits non-zero.
#pragma once

#include <stdexcept>
#include <string>

namespace wami {

// Base of every error the user can cause (bad file, bad option, inconsistent dataset).
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A file that cannot be opened, is truncated, malformed or lies about its contents.
// The message always starts with the file's path.
class FileError : public Error {
 public:
  FileError(const std::string& path, const std::string& problem);
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

// An option out of its bounds; the message names the option and its bounds.
class InvalidOption : public Error {
 public:
  using Error::Error;
};

[[noreturn]] void CheckFailed(const char* file, int line, const char* condition, const std::string& message);

}  // namespace wami

// For bugs only: aborts with the failed condition. Never used to validate user input.
#define WAMI_CHECK(cond)                                                  \
  do {                                                                    \
    if (!(cond)) ::wami::CheckFailed(__FILE__, __LINE__, #cond, "");      \
  } while (false)
#define WAMI_CHECK_MSG(cond, msg)                                         \
  do {                                                                    \
    if (!(cond)) ::wami::CheckFailed(__FILE__, __LINE__, #cond, (msg));   \
  } while (false)
