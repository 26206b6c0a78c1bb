#include "wami/core/option_fields.h"

#include <charconv>
#include <cmath>
#include <fmt/format.h>
#include <map>

#include "wami/core/error.h"

namespace wami {

using nlohmann::json;

std::string FieldValueString(const OptionField& field) {
  return std::visit(
      [](auto* p) -> std::string {
        using T = std::remove_pointer_t<decltype(p)>;
        if constexpr (std::is_same_v<T, bool>) return *p ? "true" : "false";
        else if constexpr (std::is_same_v<T, std::string>) return *p;
        else if constexpr (std::is_same_v<T, double>) return fmt::format("{}", *p);
        else return std::to_string(*p);
      },
      field.ref);
}

namespace {
template <class T>
bool ParseNumber(const std::string& text, T* out) {
  const char* end = text.data() + text.size();
  auto [ptr, ec] = std::from_chars(text.data(), end, *out);
  return ec == std::errc() && ptr == end;
}
}  // namespace

void SetField(const OptionField& field, const std::string& text, const std::string& where) {
  const auto bad = [&](const char* what) {
    return InvalidOption(fmt::format("{}: {} must be {}, got '{}'", where, field.name, what, text));
  };
  std::visit(
      [&](auto* p) {
        using T = std::remove_pointer_t<decltype(p)>;
        if constexpr (std::is_same_v<T, bool>) {
          if (text == "true" || text == "1" || text == "on") *p = true;
          else if (text == "false" || text == "0" || text == "off") *p = false;
          else throw bad("true or false");
        } else if constexpr (std::is_same_v<T, std::string>) {
          *p = text;
        } else if constexpr (std::is_same_v<T, double>) {
          double v;
          if (!ParseNumber(text, &v) || !std::isfinite(v)) throw bad("a finite number");
          *p = v;
        } else {
          T v;
          if (!ParseNumber(text, &v)) throw bad(std::is_signed_v<T> ? "an integer" : "a non-negative integer");
          *p = v;
        }
      },
      field.ref);
}

nlohmann::ordered_json FieldsToJson(const std::vector<OptionField>& fields) {
  nlohmann::ordered_json out = nlohmann::ordered_json::object();
  for (const auto& f : fields) {
    nlohmann::ordered_json* node = &out;
    std::size_t start = 0;
    for (std::size_t dot; (dot = f.name.find('.', start)) != std::string::npos; start = dot + 1)
      node = &(*node)[f.name.substr(start, dot - start)];
    const std::string key = f.name.substr(start);
    std::visit([&](auto* p) { (*node)[key] = *p; }, f.ref);
  }
  return out;
}

namespace {
void ApplyNode(const std::map<std::string, const OptionField*>& by_name, const json& j, const std::string& prefix,
               const std::string& where) {
  if (!j.is_object()) throw InvalidOption(fmt::format("{}: expected a JSON object of options", where));
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string name = prefix + it.key();
    if (it->is_object()) {
      ApplyNode(by_name, *it, name + ".", where);
      continue;
    }
    auto found = by_name.find(name);
    if (found == by_name.end()) throw InvalidOption(fmt::format("{}: unknown option '{}'", where, name));
    const OptionField& field = *found->second;
    const json& v = *it;
    std::string text;
    const bool is_bool = std::holds_alternative<bool*>(field.ref);
    const bool is_string = std::holds_alternative<std::string*>(field.ref);
    if (is_bool && v.is_boolean()) text = v.get<bool>() ? "true" : "false";
    else if (is_string && v.is_string()) text = v.get<std::string>();
    else if (!is_bool && !is_string && v.is_number_integer()) text = v.dump();
    else if (!is_bool && !is_string && v.is_number()) text = fmt::format("{}", v.get<double>());
    else
      throw InvalidOption(fmt::format("{}: option '{}' must be {}, got {}", where, name,
                                      is_bool ? "a boolean" : is_string ? "a string" : "a number", v.dump()));
    SetField(field, text, where);
  }
}
}  // namespace

void ApplyJson(const std::vector<OptionField>& fields, const json& j, const std::string& where) {
  std::map<std::string, const OptionField*> by_name;
  for (const auto& f : fields) by_name[f.name] = &f;
  ApplyNode(by_name, j, "", where);
}

}  // namespace wami
