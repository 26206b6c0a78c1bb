// The run report: one self-contained HTML file (inline CSS, no scripts, no network) plus the PNGs it
// shows in report_files/ beside it.
#pragma once

#include <filesystem>
#include <optional>
#include <string>

#include "wami/pipeline/run.h"
#include "wami/scene/dataset.h"

namespace wami {

// Writes out/report.html and out/report_files/*.png; returns the HTML's path. `sim_dir`: the simulated
// collection (pictures of its truth and references are shown).
std::string WriteRunReport(const std::filesystem::path& out, const RunReport& report, const Dataset& dataset,
                           const std::optional<std::filesystem::path>& sim_dir);

// Text made safe inside HTML.
std::string HtmlEscape(const std::string& text);

}  // namespace wami
