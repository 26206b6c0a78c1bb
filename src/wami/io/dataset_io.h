// Reading and writing the dataset manifest (dataset.json; schema in docs/dataset.md).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "wami/scene/dataset.h"

namespace wami {

// Reads and validates a manifest (a dataset.json file, or a folder holding one). Every problem found
// is reported at once in one FileError: "<path>: 3 problems: frames[2].time_s: ...; ...". Frames whose
// image file is missing are kept, with a warning: the stages skip them and list them in their reports
// (an error only when no frame's image exists); a missing product is a warning too.
Dataset ReadDataset(const std::filesystem::path& path);
// Every problem of the manifest, the missing files included (empty when valid and complete).
std::vector<std::string> ValidateDataset(const Dataset& dataset, bool check_files = true);

nlohmann::json DatasetToJson(const Dataset& dataset);
// Parses without validating files; `problems` receives schema problems.
Dataset DatasetFromJson(const nlohmann::json& j, std::vector<std::string>* problems);
// Writes `dataset.json` into `folder` atomically.
void WriteDataset(const std::filesystem::path& folder, const Dataset& dataset);

}  // namespace wami
