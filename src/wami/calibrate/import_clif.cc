#include "wami/calibrate/import_clif.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "spdlog/spdlog.h"
#include "wami/calibrate/navigation.h"
#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/io/cameras_io.h"
#include "wami/io/dataset_io.h"
#include "wami/io/image.h"

namespace wami {

namespace fs = std::filesystem;
using nlohmann::ordered_json;

void ImportOptions::Check() const {
  if (images.empty()) throw InvalidOption("import: --images FOLDER is required");
  if (pos.empty()) throw InvalidOption("import: --pos FOLDER is required");
  if (!(focal_px > 10 && focal_px < 1e6)) throw InvalidOption(fmt::format("import: focal_px must be in (10, 1e6), got {}", focal_px));
  if (altitude_unit != "auto" && altitude_unit != "m" && altitude_unit != "ft")
    throw InvalidOption(fmt::format("import: altitude_unit must be auto, m or ft, got '{}'", altitude_unit));
  static const char* kSigns[] = {"+roll+pitch", "-roll+pitch", "+roll-pitch", "-roll-pitch"};
  if (std::find(std::begin(kSigns), std::end(kSigns), attitude_signs) == std::end(kSigns))
    throw InvalidOption(fmt::format("import: attitude_signs must be +roll+pitch, -roll+pitch, +roll-pitch or "
                                    "-roll-pitch, got '{}'", attitude_signs));
  if (!(ground_min_m < ground_max_m))
    throw InvalidOption(fmt::format("import: ground_min_m ({}) must be below ground_max_m ({})", ground_min_m, ground_max_m));
  for (double a : {mount_roll_deg, mount_pitch_deg, mount_yaw_deg})
    if (!(std::abs(a) <= 180)) throw InvalidOption(fmt::format("import: mount angles must be within +-180 deg, got {}", a));
}

ordered_json ImportReport::ToJson() const {
  ordered_json j;
  j["frames"] = frames;
  j["skipped"] = skipped;
  j["problems"] = problems;
  j["crs"] = crs;
  j["duration_s"] = duration_s;
  j["frame_rate_hz"] = frame_rate_hz;
  j["mean_altitude_m"] = mean_altitude_m;
  auto hyp = [](const ImportHypothesis& h) {
    return ordered_json{{"altitude_unit", h.altitude_unit}, {"attitude_signs", h.attitude_signs},
                        {"ground_z", h.ground_z}, {"aim_spread_m", h.spread_m}};
  };
  j["chosen"] = hyp(chosen);
  j["ambiguous"] = ambiguous;
  ordered_json all = ordered_json::array();
  for (const auto& h : hypotheses) all.push_back(hyp(h));
  j["hypotheses"] = all;
  return j;
}

namespace {

struct Frame {
  fs::path image;
  PosRecord pos;
};

GpsInsRecord Navigation(const PosRecord& p, double metres_per_unit, double roll_sign, double pitch_sign) {
  GpsInsRecord n;
  n.position = Geodetic::FromDegrees(p.lat_deg, p.lon_deg, p.altitude_raw * metres_per_unit);
  n.attitude.yaw = DegToRad(p.yaw_deg);
  n.attitude.pitch = DegToRad(pitch_sign * p.pitch_deg);
  n.attitude.roll = DegToRad(roll_sign * p.roll_deg);
  return n;
}

}  // namespace

ImportReport ImportPosCollection(const ImportOptions& options, const fs::path& out) {
  options.Check();
  ImportReport report;
  std::error_code ec;
  if (!fs::is_directory(options.pos, ec)) throw FileError(options.pos, "not a folder of POS records");
  if (!fs::is_directory(options.images, ec)) throw FileError(options.images, "not a folder of frames");

  // Frames: every POS record with a frame of the same name.
  std::vector<fs::path> pos_files;
  for (const auto& e : fs::directory_iterator(options.pos))
    if (e.is_regular_file() && LowerExtension(e.path()) == "txt") pos_files.push_back(e.path());
  std::sort(pos_files.begin(), pos_files.end());
  std::vector<Frame> frames;
  for (const fs::path& p : pos_files) {
    fs::path image;
    for (const char* ext : {".jpg", ".jpeg", ".png", ".tif", ".tiff", ".JPG", ".PNG", ".TIF"}) {
      const fs::path candidate = fs::path(options.images) / (p.stem().string() + ext);
      if (fs::is_regular_file(candidate, ec)) {
        image = candidate;
        break;
      }
    }
    if (image.empty()) {
      report.problems.push_back(p.filename().string() + ": no frame of that name in " + options.images);
      ++report.skipped;
      continue;
    }
    try {
      frames.push_back({image, ReadPos(p)});
    } catch (const FileError& e) {
      report.problems.push_back(e.what());
      ++report.skipped;
    }
  }
  if (frames.size() < 2)
    throw FileError(options.pos, fmt::format("needs at least 2 POS records with frames, found {}", frames.size()));
  for (const std::string& p : report.problems) spdlog::warn("import: skipped {}", p);
  std::stable_sort(frames.begin(), frames.end(), [](const Frame& a, const Frame& b) {
    return a.pos.gps_week * 604800.0 + a.pos.gps_seconds_of_week < b.pos.gps_week * 604800.0 + b.pos.gps_seconds_of_week;
  });

  const cv::Mat first = ReadImage(frames.front().image);
  const ProjectedCrs crs = options.crs.empty()
                               ? ProjectedCrs::UtmFor(Geodetic::FromDegrees(frames[0].pos.lat_deg, frames[0].pos.lon_deg, 0))
                               : ProjectedCrs(options.crs);
  report.crs = crs.epsg() ? fmt::format("EPSG:{}", *crs.epsg()) : crs.wkt();
  const Boresight mount{DegToRad(options.mount_roll_deg), DegToRad(options.mount_pitch_deg), DegToRad(options.mount_yaw_deg)};
  const Eigen::Matrix3d body_from_camera = mount.BodyFromCamera();

  // Origin: the mean horizontal position, to the metre.
  Eigen::Vector2d mean_xy = Eigen::Vector2d::Zero();
  for (const Frame& f : frames)
    mean_xy += crs.ProjectedFromGeodetic(Geodetic::FromDegrees(f.pos.lat_deg, f.pos.lon_deg, 0)).head<2>();
  mean_xy /= double(frames.size());
  const Eigen::Vector3d origin(std::round(mean_xy.x()), std::round(mean_xy.y()), 0.0);

  // Hypotheses on the POS conventions, judged by how tightly the optical axes meet on the ground.
  struct Unit {
    const char* name;
    double metres;
  };
  std::vector<Unit> units = {{"m", 1.0}, {"ft", 0.3048}};
  if (options.altitude_unit != "auto")
    units.erase(std::remove_if(units.begin(), units.end(), [&](const Unit& u) { return options.altitude_unit != u.name; }),
                units.end());
  const std::vector<std::string> signs = {"+roll+pitch", "-roll+pitch", "+roll-pitch", "-roll-pitch"};
  for (const Unit& unit : units)
    for (const std::string& sign : signs) {
      const double roll_sign = sign[0] == '-' ? -1 : 1, pitch_sign = sign[5] == '-' ? -1 : 1;
      std::vector<Rigid3d> cams;
      double mean_alt = 0;
      for (const Frame& f : frames) {
        const GpsInsRecord nav = Navigation(f.pos, unit.metres, roll_sign, pitch_sign);
        mean_alt += nav.position.height;
        cams.push_back(CamFromWorldFromNavigation(nav, body_from_camera, crs, origin));
      }
      mean_alt /= double(frames.size());
      // Ground height: searched over the plausible band below the aircraft.
      const StareFit fit = FitStareGround(cams, options.ground_min_m, std::min(options.ground_max_m, mean_alt - 300));
      const ImportHypothesis h{unit.name, sign, fit.ground_z, fit.spread_m};
      report.hypotheses.push_back(h);
    }
  std::sort(report.hypotheses.begin(), report.hypotheses.end(),
            [](const ImportHypothesis& a, const ImportHypothesis& b) { return a.spread_m < b.spread_m; });
  // The unit: the tighter stare with the configured attitude signs.
  std::vector<ImportHypothesis> same_signs;
  for (const auto& h : report.hypotheses)
    if (h.attitude_signs == options.attitude_signs) same_signs.push_back(h);
  report.chosen = same_signs.front();
  if (!std::isfinite(report.chosen.spread_m))
    throw FileError(options.pos, "no reading of the POS altitude puts a plausible ground under the camera's aim");
  report.ambiguous = same_signs.size() > 1 && same_signs[1].spread_m < 1.5 * report.chosen.spread_m;
  if (report.ambiguous)
    spdlog::warn("import: POS altitude unit ambiguous: {} gives an aim spread of {:.0f} m, {} {:.0f} m",
                 report.chosen.altitude_unit, report.chosen.spread_m, same_signs[1].altitude_unit, same_signs[1].spread_m);

  // The dataset.
  const double metres = report.chosen.altitude_unit == "ft" ? 0.3048 : 1.0;
  const double roll_sign = report.chosen.attitude_signs[0] == '-' ? -1 : 1;
  const double pitch_sign = report.chosen.attitude_signs[5] == '-' ? -1 : 1;
  fs::create_directories(out / "frames", ec);
  if (ec) throw FileError(out.string(), "cannot create the folder: " + ec.message());
  fs::remove(out / "dataset.json", ec);  // until the end, the folder is not a finished dataset
  Dataset ds;
  ds.name = fs::path(options.images).parent_path().filename().string() + "-import";
  ds.description = fmt::format("imported by wami import from {} and {} (POS altitude in {}, attitude signs {})",
                               options.images, options.pos, report.chosen.altitude_unit, report.chosen.attitude_signs);
  ds.crs = report.crs;
  ds.origin = origin;
  CameraRecord cam;
  cam.id = 0;
  cam.name = "camera-0";
  cam.intrinsics = Camera::Pinhole(first.cols, first.rows, options.focal_px, 0.5 * (first.cols - 1), 0.5 * (first.rows - 1));
  cam.mount = mount;
  ds.cameras = {cam};
  double mean_alt = 0;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    FrameRecord fr;
    fr.id = std::int64_t(k);
    // Frames are linked (or, where links are not possible, copied) into the dataset folder.
    fr.image = "frames/" + frames[k].image.filename().string();
    const fs::path link = out / fr.image;
    fs::remove(link, ec);
    fs::create_symlink(fs::absolute(frames[k].image), link, ec);
    if (ec) {
      ec.clear();
      fs::copy_file(frames[k].image, link, fs::copy_options::overwrite_existing, ec);
      if (ec) throw FileError(link.string(), "cannot link or copy the frame: " + ec.message());
    }
    fr.time_s = frames[k].pos.gps_week * 604800.0 + frames[k].pos.gps_seconds_of_week;
    fr.camera_id = 0;
    fr.gps_ins = Navigation(frames[k].pos, metres, roll_sign, pitch_sign);
    mean_alt += fr.gps_ins->position.height;
    ds.frames.push_back(fr);
  }
  report.frames = int(ds.frames.size());
  report.mean_altitude_m = mean_alt / double(frames.size());
  report.duration_s = ds.frames.back().time_s - ds.frames.front().time_s;
  report.frame_rate_hz = report.duration_s > 0 ? (report.frames - 1) / report.duration_s : 0;
  WriteFileAtomic(out / "import_report.json", report.ToJson().dump(2) + "\n");
  WriteDataset(out, ds);
  return report;
}

}  // namespace wami
