// Reading and writing the dataset manifest (dataset.json; schema in docs/dataset.md).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "wami/scene/dataset.h"

namespace wami {

// Reads and validates a manifest (a dataset.json file, or a folder holding one). Every problem found
// is reported at once in one FileError: "<path>: 3 problems: frames[2].image: no such file; ...".
Dataset ReadDataset(const std::filesystem::path& path);
// The problems ReadDataset would report, without throwing (empty when valid).
std::vector<std::string> ValidateDataset(const Dataset& dataset, bool check_files = true);

nlohmann::json DatasetToJson(const Dataset& dataset);
// Parses without validating files; `problems` receives schema problems.
Dataset DatasetFromJson(const nlohmann::json& j, std::vector<std::string>* problems);
// Writes `dataset.json` into `folder` atomically.
void WriteDataset(const std::filesystem::path& folder, const Dataset& dataset);

}  // namespace wami
