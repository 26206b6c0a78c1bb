#include "wami/app/json_config.h"

#include <nlohmann/json.hpp>
#include <sstream>

namespace wami {

using nlohmann::json;

namespace {
std::string Scalar(const json& v) {
  if (v.is_string()) return v.get<std::string>();
  if (v.is_boolean()) return v.get<bool>() ? "true" : "false";
  if (v.is_number_integer()) return std::to_string(v.get<long long>());
  if (v.is_number()) {
    std::ostringstream s;
    s.precision(17);
    s << v.get<double>();
    return s.str();
  }
  throw CLI::ConversionError("config value " + v.dump() + " is not a boolean, number or string");
}

void Walk(const json& j, std::vector<std::string>& parents, std::vector<CLI::ConfigItem>& out) {
  for (auto it = j.begin(); it != j.end(); ++it) {
    if (it->is_object()) {
      parents.push_back(it.key());
      Walk(*it, parents, out);
      parents.pop_back();
      continue;
    }
    CLI::ConfigItem item;
    item.parents = parents;
    item.name = it.key();
    if (it->is_array()) {
      for (const auto& v : *it) item.inputs.push_back(Scalar(v));
    } else {
      item.inputs.push_back(Scalar(*it));
    }
    out.push_back(item);
  }
}
}  // namespace

std::vector<CLI::ConfigItem> JsonConfig::from_config(std::istream& input) const {
  json j;
  try {
    j = json::parse(input);
  } catch (const json::parse_error& e) {
    throw CLI::ParseError("config file is not valid JSON: " + std::string(e.what()), CLI::ExitCodes::ConversionError);
  }
  if (!j.is_object()) throw CLI::ParseError("config file must hold a JSON object", CLI::ExitCodes::ConversionError);
  std::vector<CLI::ConfigItem> items;
  std::vector<std::string> parents;
  Walk(j, parents, items);
  return items;
}

std::string JsonConfig::to_config(const CLI::App* app, bool default_also, bool, std::string) const {
  json j = json::object();
  std::function<void(const CLI::App*, json&)> dump = [&](const CLI::App* a, json& node) {
    for (const CLI::Option* opt : a->get_options()) {
      if (opt->get_lnames().empty() || !opt->get_configurable()) continue;
      const std::string name = opt->get_lnames()[0];
      if (name == "help" || name == "config") continue;
      std::string value;
      if (opt->count() > 0) value = opt->as<std::string>();
      else if (default_also) value = opt->get_default_str();
      else continue;
      node[name] = value;
    }
    for (const CLI::App* sub : a->get_subcommands({})) {
      json child = json::object();
      dump(sub, child);
      if (!child.empty()) node[sub->get_name()] = child;
    }
  };
  dump(app, j);
  return j.dump(2) + "\n";
}

}  // namespace wami
