#include "wami/io/dataset_io.h"

#include <cmath>
#include <set>

#include "spdlog/fmt/fmt.h"
#include "spdlog/spdlog.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"

namespace wami {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// Reads typed fields and records every problem instead of stopping at the first.
class Reader {
 public:
  explicit Reader(std::vector<std::string>* problems) : problems_(problems) {}
  template <typename T>
  bool Get(const json& j, const std::string& key, const std::string& where, T* out, bool required = true) {
    if (!j.is_object() || !j.contains(key)) {
      if (required) problems_->push_back(where + "." + key + ": missing");
      return false;
    }
    try {
      *out = j.at(key).get<T>();
      if constexpr (std::is_floating_point_v<T>) {
        if (!std::isfinite(*out)) {
          problems_->push_back(where + "." + key + ": not a finite number");
          return false;
        }
      }
      return true;
    } catch (const json::exception&) {
      problems_->push_back(fmt::format("{}.{}: wrong type ({})", where, key, j.at(key).type_name()));
      return false;
    }
  }
  void Problem(const std::string& p) { problems_->push_back(p); }

 private:
  std::vector<std::string>* problems_;
};

json Vec3(const Eigen::Vector3d& v) { return json::array({v.x(), v.y(), v.z()}); }
bool ReadVec3(Reader& r, const json& j, const std::string& key, const std::string& where, Eigen::Vector3d* out, bool required) {
  std::vector<double> v;
  if (!r.Get(j, key, where, &v, required)) return false;
  if (v.size() != 3 || !std::all_of(v.begin(), v.end(), [](double x) { return std::isfinite(x); })) {
    r.Problem(where + "." + key + ": expected 3 finite numbers");
    return false;
  }
  *out = Eigen::Vector3d(v[0], v[1], v[2]);
  return true;
}
}  // namespace

json DatasetToJson(const Dataset& d) {
  json j;
  j["schema"] = "wami.dataset";
  j["schema_version"] = kDatasetSchemaVersion;
  j["name"] = d.name;
  j["description"] = d.description;
  j["crs"] = d.crs;
  j["origin"] = Vec3(d.origin);
  j["cameras"] = json::array();
  for (const auto& c : d.cameras) {
    const Camera& k = c.intrinsics;
    j["cameras"].push_back({{"id", c.id},
                            {"name", c.name},
                            {"model", "OPENCV"},
                            {"width", k.width},
                            {"height", k.height},
                            {"fx", k.params[0]}, {"fy", k.params[1]}, {"cx", k.params[2]}, {"cy", k.params[3]},
                            {"k1", k.params[4]}, {"k2", k.params[5]}, {"p1", k.params[6]}, {"p2", k.params[7]},
                            {"k3", k.params[8]},
                            {"pixel_pitch_m", k.pixel_pitch_m},
                            {"boresight_roll_deg", RadToDeg(c.mount.roll)},
                            {"boresight_pitch_deg", RadToDeg(c.mount.pitch)},
                            {"boresight_yaw_deg", RadToDeg(c.mount.yaw)}});
  }
  j["frames"] = json::array();
  for (const auto& f : d.frames) {
    json jf = {{"id", f.id}, {"image", f.image}, {"time_s", f.time_s}, {"camera_id", f.camera_id}};
    if (f.gps_ins) {
      const auto& g = *f.gps_ins;
      jf["gps_ins"] = {{"lat_deg", RadToDeg(g.position.lat)},
                       {"lon_deg", RadToDeg(g.position.lon)},
                       {"height_m", g.position.height},
                       {"yaw_deg", RadToDeg(g.attitude.yaw)},
                       {"pitch_deg", RadToDeg(g.attitude.pitch)},
                       {"roll_deg", RadToDeg(g.attitude.roll)},
                       {"position_sigma_m", Vec3(g.position_sigma_m)},
                       {"attitude_sigma_deg", Vec3(g.attitude_sigma_rad * (180.0 / M_PI))}};
    }
    j["frames"].push_back(jf);
  }
  j["products"] = d.products;
  return j;
}

Dataset DatasetFromJson(const json& j, std::vector<std::string>* problems) {
  Reader r(problems);
  Dataset d;
  if (!j.is_object()) {
    r.Problem("the manifest is not a JSON object");
    return d;
  }
  std::string schema;
  if (r.Get(j, "schema", "dataset", &schema) && schema != "wami.dataset")
    r.Problem("dataset.schema: expected \"wami.dataset\", got \"" + schema + "\"");
  int version = 0;
  if (r.Get(j, "schema_version", "dataset", &version) && version != kDatasetSchemaVersion)
    r.Problem(fmt::format("dataset.schema_version: {} is not supported (this wami reads version {})", version, kDatasetSchemaVersion));
  r.Get(j, "name", "dataset", &d.name, false);
  r.Get(j, "description", "dataset", &d.description, false);
  r.Get(j, "crs", "dataset", &d.crs);
  ReadVec3(r, j, "origin", "dataset", &d.origin, false);
  if (j.contains("cameras") && j["cameras"].is_array()) {
    for (std::size_t i = 0; i < j["cameras"].size(); ++i) {
      const json& jc = j["cameras"][i];
      const std::string w = fmt::format("cameras[{}]", i);
      CameraRecord c;
      r.Get(jc, "id", w, &c.id);
      r.Get(jc, "name", w, &c.name, false);
      std::string model = "OPENCV";
      if (r.Get(jc, "model", w, &model, false) && model != "OPENCV" && model != "PINHOLE")
        r.Problem(w + ".model: \"" + model + "\" is not supported (OPENCV, PINHOLE)");
      r.Get(jc, "width", w, &c.intrinsics.width);
      r.Get(jc, "height", w, &c.intrinsics.height);
      static const char* names[] = {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"};
      for (int k = 0; k < camera_param::kCount; ++k) r.Get(jc, names[k], w, &c.intrinsics.params[k], k < 4);
      r.Get(jc, "pixel_pitch_m", w, &c.intrinsics.pixel_pitch_m, false);
      double deg = 0;
      if (r.Get(jc, "boresight_roll_deg", w, &deg, false)) c.mount.roll = DegToRad(deg);
      if (r.Get(jc, "boresight_pitch_deg", w, &deg, false)) c.mount.pitch = DegToRad(deg);
      if (r.Get(jc, "boresight_yaw_deg", w, &deg, false)) c.mount.yaw = DegToRad(deg);
      d.cameras.push_back(c);
    }
  } else {
    r.Problem("dataset.cameras: missing or not an array");
  }
  if (j.contains("frames") && j["frames"].is_array()) {
    for (std::size_t i = 0; i < j["frames"].size(); ++i) {
      const json& jf = j["frames"][i];
      const std::string w = fmt::format("frames[{}]", i);
      FrameRecord f;
      r.Get(jf, "id", w, &f.id);
      r.Get(jf, "image", w, &f.image);
      r.Get(jf, "time_s", w, &f.time_s);
      r.Get(jf, "camera_id", w, &f.camera_id);
      if (jf.is_object() && jf.contains("gps_ins")) {
        const json& jg = jf["gps_ins"];
        const std::string wg = w + ".gps_ins";
        GpsInsRecord g;
        double lat = 0, lon = 0, yaw = 0, pitch = 0, roll = 0;
        bool ok = r.Get(jg, "lat_deg", wg, &lat) & r.Get(jg, "lon_deg", wg, &lon) & r.Get(jg, "height_m", wg, &g.position.height) &
                  r.Get(jg, "yaw_deg", wg, &yaw) & r.Get(jg, "pitch_deg", wg, &pitch) & r.Get(jg, "roll_deg", wg, &roll);
        if (ok && (std::abs(lat) > 90 || std::abs(lon) > 360))
          r.Problem(fmt::format("{}: latitude {} / longitude {} out of range", wg, lat, lon));
        g.position.lat = DegToRad(lat);
        g.position.lon = DegToRad(lon);
        g.attitude = {DegToRad(yaw), DegToRad(pitch), DegToRad(roll)};
        ReadVec3(r, jg, "position_sigma_m", wg, &g.position_sigma_m, false);
        Eigen::Vector3d sigma_deg = Eigen::Vector3d::Zero();
        if (ReadVec3(r, jg, "attitude_sigma_deg", wg, &sigma_deg, false)) g.attitude_sigma_rad = sigma_deg * (M_PI / 180.0);
        f.gps_ins = g;
      }
      d.frames.push_back(f);
    }
  } else {
    r.Problem("dataset.frames: missing or not an array");
  }
  if (j.contains("products")) {
    try {
      d.products = j["products"].get<std::map<std::string, std::string>>();
    } catch (const json::exception&) {
      r.Problem("dataset.products: expected an object of role -> relative path");
    }
  }
  return d;
}

std::vector<std::string> ValidateDataset(const Dataset& d, bool check_files) {
  std::vector<std::string> problems;
  if (d.crs.empty()) {
    problems.push_back("dataset.crs: empty");
  } else {
    try {
      ProjectedCrs crs(d.crs);
    } catch (const Error& e) {
      problems.push_back(std::string("dataset.crs: ") + e.what());
    }
  }
  std::set<int> camera_ids;
  for (std::size_t i = 0; i < d.cameras.size(); ++i) {
    const std::string w = fmt::format("cameras[{}]", i);
    if (!camera_ids.insert(d.cameras[i].id).second) problems.push_back(fmt::format("{}.id: {} is used twice", w, d.cameras[i].id));
    try {
      d.cameras[i].intrinsics.Check(w);
    } catch (const Error& e) {
      problems.push_back(e.what());
    }
  }
  if (d.frames.empty()) problems.push_back("dataset.frames: no frames");
  std::set<std::int64_t> frame_ids;
  for (std::size_t i = 0; i < d.frames.size(); ++i) {
    const FrameRecord& f = d.frames[i];
    const std::string w = fmt::format("frames[{}]", i);
    if (!frame_ids.insert(f.id).second) problems.push_back(fmt::format("{}.id: {} is used twice", w, f.id));
    if (!camera_ids.count(f.camera_id)) problems.push_back(fmt::format("{}.camera_id: no camera {}", w, f.camera_id));
    if (i > 0 && f.time_s < d.frames[i - 1].time_s)
      problems.push_back(fmt::format("{}.time_s: {} is earlier than the previous frame's {}", w, f.time_s, d.frames[i - 1].time_s));
    if (f.image.empty()) {
      problems.push_back(w + ".image: empty");
    } else if (fs::path(f.image).is_absolute() || f.image.find("..") != std::string::npos) {
      problems.push_back(w + ".image: must be a path inside the dataset folder, got \"" + f.image + "\"");
    } else if (check_files && !fs::is_regular_file(d.Resolve(f.image))) {
      problems.push_back(w + ".image: no such file \"" + f.image + "\"");
    }
  }
  for (const auto& [role, rel] : d.products) {
    if (check_files && !fs::exists(d.Resolve(rel))) problems.push_back("products." + role + ": no such file \"" + rel + "\"");
  }
  return problems;
}

Dataset ReadDataset(const fs::path& path_in) {
  fs::path path = path_in;
  if (fs::is_directory(path)) path /= "dataset.json";
  const std::string where = path.string();
  const std::string text = ReadFileText(path);
  json j;
  try {
    j = json::parse(text);
  } catch (const json::parse_error& e) {
    throw FileError(where, fmt::format("not valid JSON (byte {}): {}", e.byte, e.what()));
  }
  std::vector<std::string> problems;
  Dataset d = DatasetFromJson(j, &problems);
  d.root = path.parent_path().empty() ? fs::path(".") : path.parent_path();
  // The files are checked apart: a missing frame is skipped by the stages (each lists it in its report),
  // a missing product only matters to the stage that reads it; no frame at all is an error.
  const auto more = ValidateDataset(d, false);
  problems.insert(problems.end(), more.begin(), more.end());
  if (problems.empty()) {
    std::vector<std::string> missing;
    for (std::size_t i = 0; i < d.frames.size(); ++i)
      if (!fs::is_regular_file(d.Resolve(d.frames[i].image))) missing.push_back(d.frames[i].image);
    if (missing.size() == d.frames.size()) {
      problems.push_back(fmt::format("none of the {} frames' images exists (the first: \"{}\")", missing.size(), missing.front()));
    } else if (!missing.empty()) {
      spdlog::warn("{}: {} of {} frames' images are missing and will be skipped (the first: \"{}\")", where, missing.size(),
                   d.frames.size(), missing.front());
    }
    for (const auto& [role, rel] : d.products)
      if (!fs::exists(d.Resolve(rel))) spdlog::warn("{}: products.{}: no such file \"{}\"", where, role, rel);
  }
  if (!problems.empty()) {
    std::string all;
    const std::size_t shown = std::min<std::size_t>(problems.size(), 20);
    for (std::size_t i = 0; i < shown; ++i) all += (i ? "; " : "") + problems[i];
    if (problems.size() > shown) all += fmt::format("; and {} more", problems.size() - shown);
    throw FileError(where, fmt::format("{} problem{}: {}", problems.size(), problems.size() == 1 ? "" : "s", all));
  }
  return d;
}

void WriteDataset(const fs::path& folder, const Dataset& d) {
  fs::create_directories(folder);
  WriteFileAtomic(folder / "dataset.json", DatasetToJson(d).dump(2) + "\n");
}

}  // namespace wami
