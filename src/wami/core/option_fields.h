// One list of an options struct's fields, for config files, the command line and reports.
//
// An options struct names its fields once:
//   template <class V> void VisitFields(V& v) {
//     v("altitude_agl_m", altitude_agl_m, "flying height above the scene's ground, m");
//     v.Section("sun", sun);  // a nested options struct, names become "sun.elevation_deg"
//   }
// ListFields() flattens that into dotted names bound to the fields, so the same names work as
// `--sun.elevation_deg 30` on the command line and as {"sun": {"elevation_deg": 30}} (or the dotted key)
// in a JSON config file.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <variant>
#include <vector>

namespace wami {

using OptionRef = std::variant<bool*, int*, std::int64_t*, std::uint64_t*, double*, std::string*>;

struct OptionField {
  std::string name;  // dotted: "orbit.radius_m"
  OptionRef ref;
  std::string help;
};

namespace detail {
class FieldLister {
 public:
  explicit FieldLister(std::vector<OptionField>* out, std::string prefix = "") : out_(out), prefix_(std::move(prefix)) {}
  template <class T>
  void operator()(const char* name, T& value, const char* help) {
    out_->push_back({prefix_ + name, OptionRef(&value), help});
  }
  template <class S>
  void Section(const char* name, S& section) {
    FieldLister sub(out_, prefix_ + name + ".");
    section.VisitFields(sub);
  }

 private:
  std::vector<OptionField>* out_;
  std::string prefix_;
};
}  // namespace detail

// Fields of `options` (which must outlive the result), in declaration order.
template <class T>
std::vector<OptionField> ListFields(T& options) {
  std::vector<OptionField> fields;
  detail::FieldLister lister(&fields);
  options.VisitFields(lister);
  return fields;
}

// Current value as text ("true", "12", "0.5", "EPSG:32617").
std::string FieldValueString(const OptionField& field);
// Parses `text` into the field; throws InvalidOption "<where>: <name>: ..." when it does not parse.
void SetField(const OptionField& field, const std::string& text, const std::string& where);
// Nested JSON object of the current values.
nlohmann::ordered_json FieldsToJson(const std::vector<OptionField>& fields);
// Sets the fields named in `j` (nested objects or dotted keys). Unknown names and values of the wrong
// type throw InvalidOption naming `where` (e.g. the config file) and the key.
void ApplyJson(const std::vector<OptionField>& fields, const nlohmann::json& j, const std::string& where);

}  // namespace wami
