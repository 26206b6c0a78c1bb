// CLI11 config-file format for JSON: `--config file.json` sets the same options as the command line.
// A top-level key that names a subcommand holds that subcommand's options:
//   {"verbose": 1, "info": {"json": true}}
// Values: booleans, numbers, strings, or arrays of them (for options that take several values).
#pragma once

#include <CLI/CLI.hpp>

namespace wami {

class JsonConfig : public CLI::Config {
 public:
  std::string to_config(const CLI::App* app, bool default_also, bool write_description, std::string prefix) const override;
  std::vector<CLI::ConfigItem> from_config(std::istream& input) const override;
};

}  // namespace wami
