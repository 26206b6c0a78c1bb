// `wami info FILE...`: a summary of any file the project reads (like gdalinfo or pdal info).
#pragma once

#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

namespace wami {

struct InfoOptions {
  bool json = false;   // print JSON instead of text
  bool stats = true;   // read the data for statistics (point bounds, classes, band min/max); else header only
  void Check() const {}  // every combination is valid
};

// What a file is, as a JSON object (always has "file" and "type"). Throws wami::Error (FileError for
// a bad file) naming the file and the problem.
nlohmann::ordered_json SummarizeFile(const std::filesystem::path& path, const InfoOptions& options);
// The readable text form of a summary.
std::string FormatSummary(const nlohmann::ordered_json& summary);

}  // namespace wami
