#include "wami/io/cameras_io.h"

#include <cmath>
#include <sstream>

#include "spdlog/fmt/fmt.h"
#include "spdlog/spdlog.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/text.h"

namespace wami {


KrtdCamera ReadKrtd(const std::filesystem::path& path) {
  const std::string where = path.string();
  const std::vector<double> v = ParseNumbers(where, ReadFileText(path));
  if (v.size() < 21) throw FileError(where, fmt::format("KRTD needs at least 21 numbers (K, R, t), found {}", v.size()));
  KrtdCamera k;
  const Eigen::Matrix3d K = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(v.data());
  const Eigen::Matrix3d R = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(v.data() + 9);
  const Eigen::Vector3d t(v[18], v[19], v[20]);
  if (!(K(0, 0) > 0) || !(K(1, 1) > 0) || std::abs(K(2, 2) - 1) > 1e-9 || K(1, 0) != 0 || K(2, 0) != 0 || K(2, 1) != 0)
    throw FileError(where, "K is not an upper-triangular intrinsic matrix with positive focal lengths");
  if ((R * R.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-6 || R.determinant() < 0)
    throw FileError(where, "R is not a rotation matrix");
  if (std::abs(K(0, 1)) > 1e-9 * K(0, 0)) throw FileError(where, "K has skew, which the OPENCV camera model cannot hold");
  k.intrinsics.params[camera_param::kFx] = K(0, 0);
  k.intrinsics.params[camera_param::kFy] = K(1, 1);
  k.intrinsics.params[camera_param::kCx] = K(0, 2);
  k.intrinsics.params[camera_param::kCy] = K(1, 2);
  static const int order[] = {camera_param::kK1, camera_param::kK2, camera_param::kP1, camera_param::kP2, camera_param::kK3};
  for (std::size_t i = 21; i < v.size() && i - 21 < 5; ++i) k.intrinsics.params[order[i - 21]] = v[i];
  if (v.size() > 26 && std::any_of(v.begin() + 26, v.end(), [](double x) { return x != 0; }))
    throw FileError(where, "distortion beyond k1 k2 p1 p2 k3 is not supported");
  k.cam_from_world = Rigid3d(R, t);
  return k;
}

void WriteKrtd(const std::filesystem::path& path, const Camera& c, const Rigid3d& cam_from_world) {
  const Eigen::Matrix3d R = cam_from_world.RotationMatrix();
  const Eigen::Vector3d& t = cam_from_world.translation;
  std::string out = fmt::format("{:.17g} 0 {:.17g}\n0 {:.17g} {:.17g}\n0 0 1\n\n", c.fx(), c.cx(), c.fy(), c.cy());
  for (int r = 0; r < 3; ++r) out += fmt::format("{:.17g} {:.17g} {:.17g}\n", R(r, 0), R(r, 1), R(r, 2));
  out += fmt::format("\n{:.17g} {:.17g} {:.17g}\n\n", t.x(), t.y(), t.z());
  using namespace camera_param;
  out += fmt::format("{:.17g} {:.17g} {:.17g} {:.17g} {:.17g}\n", c.params[kK1], c.params[kK2], c.params[kP1], c.params[kP2], c.params[kK3]);
  WriteFileAtomic(path, out);
}

PosRecord ReadPos(const std::filesystem::path& path) {
  const std::string where = path.string();
  std::string text = ReadFileText(path);
  PosRecord r;
  // Some tools (MAP-Tk) prefix the record with a source tag: "MAPTK, -16.7, ...".
  const std::size_t first = text.find_first_not_of(" \t\r\n");
  if (first != std::string::npos && std::isalpha(static_cast<unsigned char>(text[first]))) {
    const std::size_t comma = text.find(',', first);
    if (comma == std::string::npos) throw FileError(where, "not a POS record (no comma-separated fields)");
    r.source = text.substr(first, comma - first);
    text.erase(0, comma + 1);
  }
  const std::vector<double> v = ParseNumbers(where, text, ',');
  if (v.size() < 8) throw FileError(where, fmt::format("a POS record needs at least 8 fields, found {}", v.size()));
  r.yaw_deg = v[0];
  r.pitch_deg = v[1];
  r.roll_deg = v[2];
  r.lat_deg = v[3];
  r.lon_deg = v[4];
  r.altitude_raw = v[5];
  r.gps_seconds_of_week = v[6];
  r.gps_week = int(v[7]);
  r.extra.assign(v.begin() + 8, v.end());
  if (std::abs(r.lat_deg) > 90 || std::abs(r.lon_deg) > 360)
    throw FileError(where, fmt::format("latitude {} / longitude {} out of range", r.lat_deg, r.lon_deg));
  if (std::abs(r.pitch_deg) > 90) throw FileError(where, fmt::format("pitch {} deg out of range", r.pitch_deg));
  return r;
}

void WriteColmapText(const std::filesystem::path& folder, const Camera& cam,
                     const std::vector<std::pair<std::string, Rigid3d>>& images, const std::string& world_comment,
                     const std::vector<ColmapPoint>& points) {
  std::error_code ec;
  std::filesystem::create_directories(folder, ec);
  if (ec) throw FileError(folder.string(), "cannot create the folder: " + ec.message());
  // Each image's 2D points (x, y, point id), and each point's track as (image id, index of the 2D point).
  std::vector<std::string> points2d(images.size());
  std::vector<int> count(images.size(), 0);
  std::string points_text =
      "# 3D point list with one line of data per point:\n"
      "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n";
  for (std::size_t p = 0; p < points.size(); ++p) {
    const ColmapPoint& pt = points[p];
    points_text += fmt::format("{} {:.4f} {:.4f} {:.4f} {} {} {} {:.4f}", p + 1, pt.xyz.x(), pt.xyz.y(), pt.xyz.z(), pt.rgb[0],
                               pt.rgb[1], pt.rgb[2], pt.error_px);
    for (const auto& [image, pixel] : pt.track) {
      WAMI_CHECK(image >= 0 && image < int(images.size()));
      std::string& line = points2d[image];
      if (!line.empty()) line += ' ';
      line += fmt::format("{:.3f} {:.3f} {}", pixel.x() + 0.5, pixel.y() + 0.5, p + 1);
      points_text += fmt::format(" {} {}", image + 1, count[image]++);
    }
    points_text += '\n';
  }
  std::string text =
      "# Image list with two lines of data per image:\n"
      "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
      "#   POINTS2D[] as (X, Y, POINT3D_ID)\n# " + world_comment + "\n";
  for (std::size_t k = 0; k < images.size(); ++k) {
    const Eigen::Quaterniond& q = images[k].second.rotation;
    const Eigen::Vector3d& t = images[k].second.translation;
    text += fmt::format("{} {:.12f} {:.12f} {:.12f} {:.12f} {:.6f} {:.6f} {:.6f} 1 {}\n{}\n", k + 1, q.w(), q.x(), q.y(),
                        q.z(), t.x(), t.y(), t.z(), images[k].first, points2d[k]);
  }
  WriteFileAtomic(folder / "images.txt", text);
  WriteFileAtomic(folder / "cameras.txt",
                  fmt::format("# Camera list with one line of data per camera:\n"
                              "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
                              "1 OPENCV {} {} {:.6f} {:.6f} {:.6f} {:.6f} {:.9f} {:.9f} {:.9f} {:.9f}\n",
                              cam.width, cam.height, cam.fx(), cam.fy(), cam.cx() + 0.5, cam.cy() + 0.5,
                              cam.params[camera_param::kK1], cam.params[camera_param::kK2], cam.params[camera_param::kP1],
                              cam.params[camera_param::kP2]));
  WriteFileAtomic(folder / "points3D.txt", points_text);
}

nlohmann::ordered_json PoseToJson(const Rigid3d& cam_from_world) {
  const Eigen::Quaterniond& q = cam_from_world.rotation;
  const Eigen::Vector3d& t = cam_from_world.translation;
  return {{"rotation_wxyz", {q.w(), q.x(), q.y(), q.z()}}, {"translation", {t.x(), t.y(), t.z()}}};
}

nlohmann::ordered_json CameraToJson(const Camera& c) {
  return {{"model", "OPENCV+k3"}, {"width", c.width}, {"height", c.height},
          {"params", {c.params[0], c.params[1], c.params[2], c.params[3], c.params[4], c.params[5], c.params[6],
                      c.params[7], c.params[8]}},
          {"params_names", {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}},
          {"pixel_pitch_m", c.pixel_pitch_m}};
}

Camera CameraFromJson(const nlohmann::json& j, const std::string& where) {
  Camera c;
  try {
    const std::string model = j.value("model", std::string("OPENCV+k3"));
    if (model != "OPENCV+k3") throw Error(fmt::format("camera model '{}' is not OPENCV+k3", model));
    c.width = j.at("width").get<int>();
    c.height = j.at("height").get<int>();
    const auto& p = j.at("params");
    if (p.size() != c.params.size()) throw Error(fmt::format("{} camera parameters, expected {}", p.size(), c.params.size()));
    for (std::size_t i = 0; i < c.params.size(); ++i) c.params[i] = p.at(i).get<double>();
    c.pixel_pitch_m = j.value("pixel_pitch_m", 0.0);
  } catch (const nlohmann::json::exception& e) {
    throw Error(fmt::format("{}: malformed camera: {}", where, e.what()));
  } catch (const Error& e) {
    throw Error(fmt::format("{}: {}", where, e.what()));
  }
  c.Check(where);
  return c;
}

CameraSet ReadCameraSet(const std::filesystem::path& path) {
  const std::string where = path.string();
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(ReadFileText(path));
  } catch (const nlohmann::json::exception& e) {
    throw FileError(where, std::string("not valid JSON: ") + e.what());
  }
  const std::string schema = j.value("schema", std::string());
  if (schema != "wami.cameras" && schema != "wami.simulation_truth")
    throw FileError(where, "not a camera file (schema '" + schema + "', expected wami.cameras)");
  CameraSet set;
  try {
    set.intrinsics = CameraFromJson(j.contains("intrinsics") ? j.at("intrinsics") : j.at("camera"), where);
    set.crs = j.value("crs", std::string());
    if (j.contains("terrain_z") && j["terrain_z"].is_number()) set.terrain_z = j["terrain_z"].get<double>();
    if (j.contains("origin")) set.origin = Eigen::Vector3d(j["origin"].at(0), j["origin"].at(1), j["origin"].at(2));
    for (const auto& f : j.at("frames")) {
      const Rigid3d pose = PoseFromJson(f.at("cam_from_world"));
      const std::string frame = f.at("frame").dump();
      if (!pose.translation.allFinite() || !pose.rotation.coeffs().allFinite())
        throw FileError(where, fmt::format("frame {}: non-finite pose", frame));
      const auto& q = f.at("cam_from_world").at("rotation_wxyz");
      const double q_norm = Eigen::Vector4d(q.at(0).get<double>(), q.at(1).get<double>(), q.at(2).get<double>(), q.at(3).get<double>()).norm();
      if (std::abs(q_norm - 1) > 1e-3) throw FileError(where, fmt::format("frame {}: rotation_wxyz is no unit quaternion (norm {:.6g})", frame, q_norm));
      // Local coordinates (CRS - origin): a camera further than this from the origin is a broken record.
      constexpr double kMaxCentreM = 1e8;  // beyond any CRS's coordinates (southern UTM northings reach 1e7)
      if (pose.translation.norm() > kMaxCentreM)
        throw FileError(where, fmt::format("frame {}: camera centre {:.3g} m from the origin (more than {:.0g} m)", frame, pose.translation.norm(), kMaxCentreM));
      if (!set.cam_from_world.emplace(f.at("frame").get<std::int64_t>(), pose).second)
        throw FileError(where, fmt::format("frame {} appears twice", frame));
    }
  } catch (const nlohmann::json::exception& e) {
    throw FileError(where, std::string("malformed camera file: ") + e.what());
  } catch (const FileError&) {
    throw;
  } catch (const Error& e) {
    throw FileError(where, e.what());
  }
  if (set.cam_from_world.empty()) throw FileError(where, "no frames");
  return set;
}

std::vector<FrameWithCamera> FramesWithCameras(const Dataset& ds, const CameraSet& cameras, const std::string& stage,
                                               std::vector<std::string>* warnings, std::vector<std::size_t>* missing) {
  std::vector<FrameWithCamera> out;
  std::size_t without = 0;
  for (std::size_t i = 0; i < ds.frames.size(); ++i) {
    const auto it = cameras.cam_from_world.find(ds.frames[i].id);
    if (it == cameras.cam_from_world.end()) {
      ++without;
      if (missing) missing->push_back(i);
      continue;
    }
    out.push_back({i, it->second});
  }
  if (without > 0) {
    warnings->push_back(fmt::format("{} of {} frames have no camera and are skipped", without, ds.frames.size()));
    spdlog::warn("{}: {}", stage, warnings->back());
  }
  return out;
}

}  // namespace wami
