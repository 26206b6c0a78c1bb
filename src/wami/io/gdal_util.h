// GDAL set-up shared by the io module: driver registration once per process, and a scope that keeps
// GDAL's messages off stderr while remembering the last one for our error text.
#pragma once

#include <cpl_error.h>
#include <gdal.h>

#include <mutex>
#include <string>

namespace wami::gdal {

inline void EnsureRegistered() {
  static std::once_flag once;  // GDAL's driver table is process-wide by GDAL's design
  std::call_once(once, [] { GDALAllRegister(); });
}

class QuietErrors {
 public:
  QuietErrors() {
    CPLErrorReset();
    CPLPushErrorHandler(CPLQuietErrorHandler);
  }
  ~QuietErrors() { CPLPopErrorHandler(); }
  QuietErrors(const QuietErrors&) = delete;
  QuietErrors& operator=(const QuietErrors&) = delete;
  static std::string Last(const char* fallback) {
    const char* m = CPLGetLastErrorMsg();
    return (m && *m) ? std::string(m) : std::string(fallback);
  }
};

}  // namespace wami::gdal
