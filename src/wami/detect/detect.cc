#include "wami/detect/detect.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/progress.h"
#include "wami/io/image.h"
#include "wami/sensor/attitude.h"
#include "wami/sensor/geodesy.h"
#include "wami/sensor/stare.h"

namespace wami {

void DetectOptions::Check() const {
  if (method != "3d" && method != "2d") throw InvalidOption(fmt::format("detect: method must be 3d or 2d, got '{}'", method));
  if (frame_step < 1) throw InvalidOption(fmt::format("detect: frame_step must be >= 1, got {}", frame_step));
  if (overlay_every < 0) throw InvalidOption("detect: overlay_every must be >= 0");
  if (learn && method != "3d") throw InvalidOption("detect: learn works with method 3d only");
  if (!(stationary_lookback_s >= 0 && stationary_lookback_s < 3600)) throw InvalidOption("detect: stationary_lookback_s must be in [0, 3600)");
  if (!(stationary_radius_m > 0 && stationary_radius_m < 100)) throw InvalidOption("detect: stationary_radius_m must be in (0, 100)");
  blobs.Check();
  model.Check();
  baseline.Check();
}

nlohmann::ordered_json DetectReport::ToJson() const {
  nlohmann::ordered_json j;
  j["method"] = method;
  j["frames_processed"] = std::count_if(frames.begin(), frames.end(), [](const FrameReport& f) { return f.skipped.empty(); });
  j["detections"] = detections;
  j["vehicles"] = vehicles;
  j["dismounts"] = dismounts;
  j["seconds"] = seconds;
  j["render_seconds"] = render_seconds;
  j["megapixels"] = megapixels;
  j["megapixels_per_second"] = megapixels_per_second;
  j["warnings"] = warnings;
  nlohmann::ordered_json fr = nlohmann::ordered_json::array();
  for (const FrameReport& f : frames) {
    nlohmann::ordered_json x = {{"frame", f.frame}, {"detections", f.detections}, {"vehicles", f.vehicles},
                                {"dismounts", f.dismounts}, {"stationary", f.stationary}, {"blobs", f.blobs.blobs},
                                {"rejected_small", f.blobs.rejected_small}, {"rejected_large", f.blobs.rejected_large},
                                {"rejected_shape", f.blobs.rejected_shape}, {"suppressed", f.blobs.suppressed}, {"saturated", f.blobs.saturated},
                                {"gain", f.gain}, {"offset", f.offset}, {"normalised", f.normalised},
                                {"seconds", f.seconds}, {"render_seconds", f.render_seconds}};
    if (!f.skipped.empty()) x["skipped"] = f.skipped;
    fr.push_back(x);
  }
  j["frames"] = fr;
  return j;
}

cv::Mat OverlayPicture(const cv::Mat& frame, const std::vector<Detection>& detections) {
  cv::Mat grey = frame;
  if (frame.channels() == 3) cv::cvtColor(frame, grey, cv::COLOR_BGR2GRAY);
  if (grey.depth() != CV_8U) grey.convertTo(grey, CV_8U, grey.depth() == CV_16U ? 1.0 / 256 : 1.0);
  cv::Mat out;
  cv::cvtColor(grey, out, cv::COLOR_GRAY2BGR);
  for (const Detection& d : detections) {
    const int arm = d.cls == "vehicle" ? 12 : 8, gap = d.cls == "vehicle" ? 4 : 3;
    const cv::Point c(int(std::lround(d.u)), int(std::lround(d.v)));
    const cv::Scalar red(0, 0, 255);
    cv::line(out, c + cv::Point(-arm, 0), c + cv::Point(-gap, 0), red, 2, cv::LINE_AA);
    cv::line(out, c + cv::Point(gap, 0), c + cv::Point(arm, 0), red, 2, cv::LINE_AA);
    cv::line(out, c + cv::Point(0, -arm), c + cv::Point(0, -gap), red, 2, cv::LINE_AA);
    cv::line(out, c + cv::Point(0, gap), c + cv::Point(0, arm), red, 2, cv::LINE_AA);
  }
  return out;
}

cv::Mat DepthPicture(const cv::Mat& range) {
  double lo = 0, hi = 1;
  std::vector<float> v;
  for (int r = 0; r < range.rows; r += 4)
    for (int c = 0; c < range.cols; c += 4)
      if (const float x = range.at<float>(r, c); std::isfinite(x)) v.push_back(x);
  if (v.size() > 10) {
    std::sort(v.begin(), v.end());
    lo = v[v.size() / 100], hi = std::max(lo + 1.0, double(v[v.size() * 99 / 100]));
  }
  cv::Mat index(range.size(), CV_8U), mask(range.size(), CV_8U);
  for (int r = 0; r < range.rows; ++r)
    for (int c = 0; c < range.cols; ++c) {
      const float x = range.at<float>(r, c);
      mask.at<std::uint8_t>(r, c) = std::isfinite(x) ? 255 : 0;
      // JET runs blue -> red; near (small range) is red.
      index.at<std::uint8_t>(r, c) = std::isfinite(x) ? cv::saturate_cast<std::uint8_t>(255.0 * (hi - x) / (hi - lo)) : 0;
    }
  cv::Mat colour;
  cv::applyColorMap(index, colour, cv::COLORMAP_JET);
  colour.setTo(cv::Scalar(0, 0, 0), mask == 0);
  return colour;
}

DetectResult Detect(const DetectOptions& options, const Dataset& ds, const CameraSet& cameras, TexturedModel* model,
                    const std::filesystem::path& out, int threads) {
  options.Check();
  const bool three_d = options.method == "3d";
  if (three_d && (!model || !model->model)) throw Error("detect: the 3d method needs a texture model (wami texture)");
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  DetectResult result;
  DetectReport& rep = result.report;
  rep.method = options.method;
  if (!out.empty() && options.overlay_every > 0) {
    std::error_code ec;
    std::filesystem::create_directories(out / "overlays", ec);
    if (ec) throw FileError((out / "overlays").string(), "cannot create the folder: " + ec.message());
  }

  // Everything runs in the frame of the model (3d) or of the cameras (2d); detections are reported in the
  // dataset's world frame.
  const Eigen::Vector3d work_origin = three_d ? model->model->origin : cameras.origin;
  const Eigen::Vector3d to_dataset = work_origin - ds.origin;
  std::vector<std::pair<const FrameRecord*, Rigid3d>> frames;
  std::vector<std::size_t> missing;
  for (const FrameWithCamera& f : FramesWithCameras(ds, cameras, "detect", &rep.warnings, &missing))
    frames.emplace_back(&ds.frames[f.index], cameras.InWorldAt(f.cam_from_world, work_origin));
  for (std::size_t i : missing) {
    FrameReport fr;
    fr.frame = ds.frames[i].id;
    fr.skipped = "no camera";
    rep.frames.push_back(fr);
  }
  if (frames.empty()) throw Error("detect: no frame has a camera");
  // Ground plane for geolocating where the range is unknown (2d, or off the model).
  double ground_z = cameras.terrain_z ? *cameras.terrain_z - (work_origin.z() - cameras.origin.z()) : 0.0;
  if (!cameras.terrain_z) {
    std::vector<Rigid3d> poses;
    for (const auto& f : frames) poses.push_back(f.second);
    const StareFit fit = FitStareGround(poses, -500, 4000);
    if (std::isfinite(fit.spread_m)) ground_z = fit.ground_z;
  }

  const RayGrid rays(cameras.intrinsics);
  Baseline2d baseline(options.baseline);
  int learned_since_stats = 0;
  StationaryFilter stationary(options.stationary_lookback_s, options.stationary_radius_m);
  Progress progress("detect", std::int64_t((frames.size() + options.frame_step - 1) / options.frame_step), "frames");
  int processed = 0;
  for (std::size_t k = 0; k < frames.size(); k += std::size_t(options.frame_step)) {
    const FrameRecord& rec = *frames[k].first;
    const Rigid3d& pose = frames[k].second;
    FrameReport fr;
    fr.frame = rec.id;
    cv::Mat image;
    try {
      image = ReadImage(ds.Resolve(rec.image));
    } catch (const FileError& e) {
      fr.skipped = e.what();
      rep.warnings.push_back(fmt::format("frame {}: {}", rec.id, e.what()));
      rep.frames.push_back(fr);
      progress.Advance();
      continue;
    }
    cv::Mat grey8 = image;
    if (image.channels() == 3) cv::cvtColor(image, grey8, cv::COLOR_BGR2GRAY);
    if (grey8.depth() != CV_8U) grey8.convertTo(grey8, CV_8U, grey8.depth() == CV_16U ? 1.0 / 256 : 1.0);
    if (grey8.cols != cameras.intrinsics.width || grey8.rows != cameras.intrinsics.height) {
      fr.skipped = fmt::format("image {}x{}, camera {}x{}", grey8.cols, grey8.rows, cameras.intrinsics.width, cameras.intrinsics.height);
      rep.warnings.push_back(fmt::format("frame {}: {}", rec.id, fr.skipped));
      rep.frames.push_back(fr);
      progress.Advance();
      continue;
    }
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<Detection> dets;
    cv::Mat range;
    if (three_d) {
      const RenderedView view = RenderPerspective(*model->scene, model->surface(), rays, pose, {true, false, true}, arena);
      fr.render_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      cv::Mat grey;
      grey8.convertTo(grey, CV_32F);
      ModelChange change;
      arena.execute([&] { change = ChangeAgainstModel(grey, view, options.model); });
      fr.gain = change.gain, fr.offset = change.offset, fr.normalised = change.normalised;
      dets = ExtractBlobs(change.z, view.range, rays, pose, ground_z, options.blobs, rec.id, &fr.blobs);
      range = view.range;
      bool sees_model = false;
      for (int r = 0; r < view.mask.rows && !sees_model; ++r) sees_model = std::memchr(view.mask.ptr(r), kTexelObserved, std::size_t(view.mask.cols));
      if (!sees_model) fr.skipped = "outside the model";
    } else {
      const Baseline2dFrame b = baseline.Push(grey8);
      if (b.z.empty()) fr.skipped = b.inliers == 0 && processed > 0 ? "registration lost; history restarted" : "background history filling";
      else dets = ExtractBlobs(b.z, cv::Mat(), rays, pose, ground_z, options.blobs, rec.id, &fr.blobs);
    }
    fr.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (three_d && options.learn) {
      model->model->AddFrame(rec.id, image, rays, pose, *model->scene, TextureSampling{}, arena);
      if (++learned_since_stats >= 10) model->stats = model->model->Stats(8, arena), learned_since_stats = 0;
    }
    for (Detection& d : dets) d.world += to_dataset;
    if (options.stationary_lookback_s > 0) fr.stationary = stationary.Apply(rec.time_s, &dets);
    for (const Detection& d : dets) ++(d.cls == "vehicle" ? fr.vehicles : fr.dismounts);
    fr.detections = int(dets.size());
    if (fr.blobs.saturated) rep.warnings.push_back(fmt::format("frame {}: more than {} blobs (a global change?); nothing reported", rec.id, options.blobs.max_blobs));
    if (fr.skipped.empty()) {
      rep.seconds += fr.seconds, rep.render_seconds += fr.render_seconds;
      rep.megapixels += grey8.total() / 1e6;
    }
    if (!out.empty() && options.overlay_every > 0 && processed % options.overlay_every == 0 && fr.skipped.empty()) {
      WriteImage(out / "overlays" / fmt::format("frame_{}.png", rec.id), OverlayPicture(grey8, dets));
      if (three_d && options.depth_pictures) WriteImage(out / "overlays" / fmt::format("depth_{}.png", rec.id), DepthPicture(range));
    }
    ++processed;
    rep.detections += dets.size();
    rep.vehicles += std::size_t(fr.vehicles), rep.dismounts += std::size_t(fr.dismounts);
    result.detections.insert(result.detections.end(), dets.begin(), dets.end());
    rep.frames.push_back(fr);
    progress.Advance();
  }
  progress.Finish();
  rep.megapixels_per_second = rep.seconds > 0 ? rep.megapixels / rep.seconds : 0;
  spdlog::info("detect ({}): {} detections ({} vehicles, {} dismounts) in {} frames, {:.1f} Mpx/s", rep.method,
               rep.detections, rep.vehicles, rep.dismounts, processed, rep.megapixels_per_second);
  return result;
}

namespace {
constexpr const char* kDetectionsHeader = "frame,u,v,score,class,lon,lat,alt,x,y,z,area_m2,length_m,width_m,polarity";
}  // namespace

std::vector<Detection> ReadDetectionsCsv(const std::filesystem::path& path, const Eigen::Vector3d& origin) {
  std::istringstream in(ReadFileText(path));
  std::string line;
  std::getline(in, line);
  if (line.rfind(kDetectionsHeader, 0) != 0) throw FileError(path.string(), "not a wami detections.csv (unexpected header)");
  std::vector<Detection> out;
  for (int row = 2; std::getline(in, line); ++row) {
    if (line.empty()) continue;
    std::vector<std::string> f;
    std::stringstream ss(line);
    for (std::string x; std::getline(ss, x, ',');) f.push_back(x);
    if (f.size() != 15) throw FileError(path.string(), fmt::format("row {}: {} fields, expected 15", row, f.size()));
    try {
      Detection d;
      d.frame = std::stoll(f[0]), d.u = std::stod(f[1]), d.v = std::stod(f[2]), d.score = std::stod(f[3]), d.cls = f[4];
      d.world = Eigen::Vector3d(std::stod(f[8]), std::stod(f[9]), std::stod(f[10])) - origin;
      d.area_m2 = std::stod(f[11]), d.length_m = std::stod(f[12]), d.width_m = std::stod(f[13]);
      d.bright = f[14] == "bright";
      out.push_back(d);
    } catch (const std::exception&) {
      throw FileError(path.string(), fmt::format("row {}: not numbers where numbers belong", row));
    }
  }
  return out;
}

void WriteDetections(const std::filesystem::path& out, const Dataset& ds, const DetectResult& result) {
  std::error_code ec;
  std::filesystem::create_directories(out, ec);
  if (ec) throw FileError(out.string(), "cannot create the folder: " + ec.message());
  const ProjectedCrs crs(ds.crs);
  nlohmann::ordered_json features = nlohmann::ordered_json::array();
  std::ostringstream csv;
  csv << kDetectionsHeader << "\n";
  for (const Detection& d : result.detections) {
    const Eigen::Vector3d p = d.world + ds.origin;
    const Geodetic g = crs.GeodeticFromProjected(p);
    const double lon = RadToDeg(g.lon), lat = RadToDeg(g.lat);
    const char* polarity = d.bright ? "bright" : "dark";
    features.push_back({{"type", "Feature"},
                        {"geometry", {{"type", "Point"}, {"coordinates", {lon, lat, g.height}}}},
                        {"properties",
                         {{"frame", d.frame}, {"u", d.u}, {"v", d.v}, {"score", d.score}, {"class", d.cls},
                          {"x", p.x()}, {"y", p.y()}, {"z", p.z()}, {"area_m2", d.area_m2}, {"length_m", d.length_m},
                          {"width_m", d.width_m}, {"polarity", polarity}}}});
    csv << fmt::format("{},{:.2f},{:.2f},{:.2f},{},{:.8f},{:.8f},{:.2f},{:.3f},{:.3f},{:.3f},{:.2f},{:.2f},{:.2f},{}\n", d.frame, d.u,
                       d.v, d.score, d.cls, lon, lat, g.height, p.x(), p.y(), p.z(), d.area_m2, d.length_m, d.width_m, polarity);
  }
  const nlohmann::ordered_json geojson = {{"type", "FeatureCollection"}, {"name", "wami detections"}, {"features", features}};
  WriteFileAtomic(out / "detections.geojson", geojson.dump(1) + "\n");
  WriteFileAtomic(out / "detections.csv", csv.str());
  WriteFileAtomic(out / "detect_report.json", result.report.ToJson().dump(2) + "\n");
}

}  // namespace wami
