#include "wami/detect/detect.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstring>
#include <deque>
#include <limits>
#include <map>
#include <memory>
#include <string_view>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "wami/core/error.h"
#include "wami/core/statistics.h"
#include "wami/core/file_util.h"
#include "wami/core/progress.h"
#include "wami/io/image.h"
#include "wami/sensor/attitude.h"
#include "wami/sensor/geodesy.h"
#include "wami/sensor/stare.h"

namespace wami {
namespace {
// A structure's shaft reaches this far below the scene's ground plane (the model's own surface hides what is
// below it), so that ground lower than the plane at its foot is covered too.
constexpr double kShaftBelowGroundM = 30.0;
// The footprint of a guided detection (track.guided_snr): a car, about 4.5 x 1.8 m; a walker, with a shadow.
constexpr double kGuidedVehicleLengthM = 4.5, kGuidedVehicleWidthM = 1.8, kGuidedDismountSizeM = 0.8;
// For a walker every pixel of it counts: its footprint is a few pixels, and a walker whose blob scored under
// the weak floor still has pixels over the growth threshold. (A car's strong pixels beside a blob too large
// for a mover continued false tracks, docs/benchmarks.md "Guided search".)
constexpr double kEveryPixel = std::numeric_limits<double>::infinity();
}  // namespace

void DetectOptions::Check() const {
  if (method != "3d" && method != "2d") throw InvalidOption(fmt::format("detect: method must be 3d or 2d, got '{}'", method));
  if (frame_step < 1) throw InvalidOption(fmt::format("detect: frame_step must be >= 1, got {}", frame_step));
  if (overlay_every < 0) throw InvalidOption("detect: overlay_every must be >= 0");
  if (learn && method != "3d") throw InvalidOption("detect: learn works with method 3d only");
  if (!(learn_exclude_z >= 0 && learn_exclude_z < 1000)) throw InvalidOption(fmt::format("detect: learn_exclude_z must be in [0, 1000), got {}", learn_exclude_z));
  if (!(stationary_lookback_s >= 0 && stationary_lookback_s < 3600)) throw InvalidOption("detect: stationary_lookback_s must be in [0, 3600)");
  if (!(stationary_radius_m > 0 && stationary_radius_m < 100)) throw InvalidOption("detect: stationary_radius_m must be in (0, 100)");
  if (!(structure_mask_radius_m >= 0 && structure_mask_radius_m <= 100))
    throw InvalidOption(fmt::format("detect: structure_mask_radius_m must be in [0, 100], got {}", structure_mask_radius_m));
  if (!(structure_mask_top_m >= 0 && structure_mask_top_m <= 1000))
    throw InvalidOption(fmt::format("detect: structure_mask_top_m must be in [0, 1000], got {}", structure_mask_top_m));
  if (!(vehicle_centre_height_m >= 0 && vehicle_centre_height_m <= 10))
    throw InvalidOption(fmt::format("detect: vehicle_centre_height_m must be in [0, 10], got {}", vehicle_centre_height_m));
  if (!(dismount_centre_height_m >= 0 && dismount_centre_height_m <= 10))
    throw InvalidOption(fmt::format("detect: dismount_centre_height_m must be in [0, 10], got {}", dismount_centre_height_m));
  blobs.Check();
  track.Check();
  model.Check();
  baseline.Check();
  models.Check();
}

void ModelChoiceOptions::Check() const {
  if (!(view_halfwidth_deg > 0 && view_halfwidth_deg <= 180))
    throw InvalidOption(fmt::format("detect: models.view_halfwidth_deg must be in (0, 180], got {}", view_halfwidth_deg));
  if (min_view_frames < 1) throw InvalidOption(fmt::format("detect: models.min_view_frames must be >= 1, got {}", min_view_frames));
  if (max_loaded < 1) throw InvalidOption(fmt::format("detect: models.max_loaded must be >= 1, got {}", max_loaded));
}

std::vector<std::size_t> ModelsToDrop(const std::vector<bool>& held, const std::vector<std::int64_t>& last_chosen, int max_loaded,
                                      bool learning) {
  WAMI_CHECK(held.size() == last_chosen.size() && max_loaded >= 1);
  std::vector<std::size_t> order;
  for (std::size_t i = 0; i < held.size(); ++i)
    if (held[i]) order.push_back(i);
  if (learning || order.size() < std::size_t(max_loaded)) return {};
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return last_chosen[a] < last_chosen[b]; });
  order.resize(order.size() - std::size_t(max_loaded) + 1);  // room for the one to be read
  return order;
}

DetectModel DetectModel::Of(TexturedModel* model) {
  WAMI_CHECK(model && model->model);
  DetectModel m;
  m.loaded = model;
  m.summary = {model->model->crs, model->model->origin, model->model->frames()};
  return m;
}

DetectModel DetectModel::FromFile(const std::filesystem::path& path) {
  DetectModel m;
  m.path = path;
  m.summary = TextureModel::ReadSummary(path);
  return m;
}

std::vector<std::filesystem::path> TextureModelFiles(const std::filesystem::path& path) {
  if (!std::filesystem::is_directory(path)) return {path};
  std::vector<std::filesystem::path> out = {path / "texture_model.bin"};
  std::vector<std::pair<int, std::filesystem::path>> sectors;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(path, ec)) {
    const std::string name = entry.path().filename().string();
    const std::string_view prefix = "view_sector_", suffix = ".bin";
    if (name.size() <= prefix.size() + suffix.size() || !name.starts_with(prefix) || !name.ends_with(suffix)) continue;
    const std::string_view digits(name.data() + prefix.size(), name.size() - prefix.size() - suffix.size());
    int k = 0;
    const auto [end, err] = std::from_chars(digits.data(), digits.data() + digits.size(), k);
    if (err == std::errc() && end == digits.data() + digits.size()) sectors.emplace_back(k, entry.path());
  }
  std::sort(sectors.begin(), sectors.end());
  for (const auto& s : sectors) out.push_back(s.second);
  return out;
}

std::size_t ChooseModelForView(const std::vector<std::vector<double>>& model_azimuths_deg, double azimuth_deg,
                               const ModelChoiceOptions& options) {
  WAMI_CHECK(!model_azimuths_deg.empty());
  std::size_t best_specific = model_azimuths_deg.size(), most = 0;
  double best_share = -1;
  std::size_t most_within = 0;
  for (std::size_t m = 0; m < model_azimuths_deg.size(); ++m) {
    const std::vector<double>& az = model_azimuths_deg[m];
    // Frames of unknown direction (NaN) count in the share's denominator only.
    const std::size_t within = std::size_t(
        std::count_if(az.begin(), az.end(), [&](double a) { return LooksFromWithin(a, azimuth_deg, options.view_halfwidth_deg); }));
    if (within > most_within) most_within = within, most = m;
    if (within >= std::size_t(options.min_view_frames)) {
      const double share = double(within) / double(az.size());
      if (share > best_share) best_share = share, best_specific = m;
    }
  }
  return best_specific < model_azimuths_deg.size() ? best_specific : most;
}

nlohmann::ordered_json DetectReport::ToJson() const {
  nlohmann::ordered_json j;
  j["method"] = method;
  j["frames_processed"] = std::count_if(frames.begin(), frames.end(), [](const FrameReport& f) { return f.skipped.empty(); });
  j["detections"] = detections;
  j["vehicles"] = vehicles;
  j["dismounts"] = dismounts;
  j["interpolated"] = interpolated;
  j["guided"] = guided;
  j["faint"] = faint;
  j["candidates"] = candidates;
  j["tracks"] = tracks;
  j["seconds"] = seconds;
  j["render_seconds"] = render_seconds;
  j["megapixels"] = megapixels;
  j["megapixels_per_second"] = megapixels_per_second;
  if (!frames_per_model.empty()) j["frames_per_model"] = frames_per_model, j["model_loads"] = model_loads;
  j["unmodelled_structures"] = unmodelled_structures;
  j["warnings"] = warnings;
  nlohmann::ordered_json fr = nlohmann::ordered_json::array();
  for (const FrameReport& f : frames) {
    nlohmann::ordered_json x = {{"frame", f.frame}, {"detections", f.detections}, {"vehicles", f.vehicles},
                                {"dismounts", f.dismounts}, {"interpolated", f.interpolated}, {"guided", f.guided}, {"faint", f.faint}, {"candidates", f.candidates}, {"stationary", f.stationary}, {"structure_px", f.structure_px}, {"blobs", f.blobs.blobs},
                                {"rejected_small", f.blobs.rejected_small}, {"rejected_large", f.blobs.rejected_large},
                                {"rejected_shape", f.blobs.rejected_shape}, {"suppressed", f.blobs.suppressed}, {"split", f.blobs.split}, {"saturated", f.blobs.saturated},
                                {"gain", f.gain}, {"offset", f.offset}, {"normalised", f.normalised},
                                {"seconds", f.seconds}, {"render_seconds", f.render_seconds}};
    if (f.model >= 0) x["model"] = f.model, x["view_azimuth_deg"] = f.view_azimuth_deg;
    if (!f.skipped.empty()) x["skipped"] = f.skipped;
    fr.push_back(x);
  }
  j["frames"] = fr;
  return j;
}

cv::Mat OverlayPicture(const cv::Mat& frame, const std::vector<Detection>& detections, const cv::Mat& structure_px) {
  cv::Mat grey = frame;
  if (frame.channels() == 3) cv::cvtColor(frame, grey, cv::COLOR_BGR2GRAY);
  if (grey.depth() != CV_8U) grey.convertTo(grey, CV_8U, grey.depth() == CV_16U ? 1.0 / 256 : 1.0);
  cv::Mat out;
  cv::cvtColor(grey, out, cv::COLOR_GRAY2BGR);
  if (!structure_px.empty() && cv::countNonZero(structure_px) > 0) {
    std::vector<std::vector<cv::Point>> outlines;
    cv::findContours(structure_px.clone(), outlines, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
    cv::drawContours(out, outlines, -1, cv::Scalar(0, 255, 255), 1, cv::LINE_8);
  }
  for (const Detection& d : detections) {
    const int arm = d.cls == "vehicle" ? 12 : 8, gap = d.cls == "vehicle" ? 4 : 3;
    const cv::Point c(int(std::lround(d.u)), int(std::lround(d.v)));
    const cv::Scalar red = d.interpolated ? cv::Scalar(0, 165, 255) : cv::Scalar(0, 0, 255);  // orange: a track's missed frame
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

MoverConfirmation::MoverConfirmation(const DetectOptions& options)
    : stationary_on_(options.stationary_lookback_s > 0),
      stationary_(options.stationary_lookback_s, options.stationary_radius_m),
      tracker_(options.track, {options.blobs.threshold, options.blobs.DismountThreshold()}) {
  for (const UnmodelledStructure& u : options.known_structures) tracker_.AddKnownStructure(u);
}

std::vector<Detection> MoverConfirmation::Push(std::int64_t frame, double time_s, std::vector<Detection> candidates, int* stationary) {
  const int dropped = stationary_on_ ? stationary_.Apply(time_s, &candidates) : 0;
  if (stationary) *stationary = dropped;
  return tracker_.Push(frame, time_s, std::move(candidates));
}

DetectOptions TrackingForFrameTimes(const DetectOptions& options, std::vector<double> times_s, std::string* warning) {
  DetectOptions o = options;
  if (!o.track.enabled || times_s.size() < 2) return o;
  std::sort(times_s.begin(), times_s.end());
  std::vector<double> steps;
  for (std::size_t i = 1; i < times_s.size(); ++i) steps.push_back(times_s[i] - times_s[i - 1]);
  const double step = Median(steps);
  if (step > o.track.max_frame_interval_s) {
    o.track.enabled = false;
    std::string stationary;
    // What the tracker's moving test would say from two positions: one that stayed within the ground a
    // min_speed_mps mover covers between the frames is standing (a parked car, an edge the model misses).
    if (o.stationary_when_untracked && o.stationary_lookback_s == 0 && step < 3000) {
      o.stationary_lookback_s = 0.99 * step;
      // At most a vehicle gate: further apart, chance neighbours (a car on another's path) would go too.
      o.stationary_radius_m = std::clamp(o.track.min_speed_mps * step, 0.5, o.track.vehicle_gate_m);
      stationary = fmt::format(" but those within {:.1f} m of one in the previous frame (stationary_when_untracked)", o.stationary_radius_m);
    }
    if (warning)
      *warning = fmt::format("tracking is off: the frames are {:.2f} s apart (median), more than track.max_frame_interval_s = {:.2f} s, "
                             "so every detection is reported{}",
                             step, o.track.max_frame_interval_s, stationary);
  }
  return o;
}

std::vector<Detection> ConfirmMovers(const DetectOptions& requested, const std::vector<Detection>& candidates,
                                     const std::map<std::int64_t, double>& frame_times, std::vector<Track>* tracks) {
  std::vector<double> times;
  for (const auto& [frame, t] : frame_times) times.push_back(t);
  const DetectOptions options = TrackingForFrameTimes(requested, times, nullptr);
  std::map<std::int64_t, std::vector<Detection>> by_frame;
  for (const Detection& d : candidates)
    if (frame_times.count(d.frame)) by_frame[d.frame].push_back(d);
  std::vector<std::pair<double, std::int64_t>> order;
  for (const auto& [frame, t] : frame_times) order.emplace_back(t, frame);
  std::sort(order.begin(), order.end());
  MoverConfirmation confirm(options);
  std::vector<Detection> out;
  for (const auto& [t, frame] : order) {
    if (frame == order.back().second) confirm.StreamEndsWithNextPush();
    auto it = by_frame.find(frame);
    std::vector<Detection> r = confirm.Push(frame, t, it == by_frame.end() ? std::vector<Detection>{} : std::move(it->second));
    out.insert(out.end(), r.begin(), r.end());
  }
  std::stable_sort(out.begin(), out.end(), [](const Detection& a, const Detection& b) { return a.frame < b.frame; });
  if (tracks) *tracks = confirm.ConfirmedTracks();
  return out;
}

DetectResult Detect(const DetectOptions& requested, const Dataset& ds, const CameraSet& cameras,
                    std::vector<DetectModel> models, const std::filesystem::path& out, int threads) {
  requested.Check();
  DetectOptions options = requested;
  const bool three_d = options.method == "3d";
  if (three_d && models.empty()) throw Error("detect: the 3d method needs a texture model (wami texture)");
  // The view azimuths each model learned from (updated as it learns), to choose one per frame.
  std::vector<std::vector<double>> model_azimuths;
  for (std::size_t m = 0; three_d && m < models.size(); ++m) {
    const TextureModelSummary& s = models[m].summary;
    if ((s.origin - models[0].summary.origin).norm() > 1e-6 || s.crs != models[0].summary.crs)
      throw Error(fmt::format("detect: texture model {}{} has another CRS or origin than model 0; give models of one scene", m,
                              models[m].path.empty() ? "" : " (" + models[m].path.string() + ")"));
    model_azimuths.emplace_back();
    for (const FrameObservation& f : s.frames) model_azimuths.back().push_back(f.view_azimuth_deg);
  }
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  DetectResult result;
  DetectReport& rep = result.report;
  // Models from files are read when first chosen; beyond models.max_loaded of them, the least recently
  // chosen is dropped (not when learning: what it learned would be lost).
  std::vector<std::unique_ptr<TexturedModel>> owned(models.size());
  std::vector<std::int64_t> last_chosen(models.size(), -1);
  auto model_at = [&](std::size_t m, std::int64_t frame_index) -> TexturedModel* {
    last_chosen[m] = frame_index;
    if (models[m].loaded) return models[m].loaded;
    if (!owned[m]) {
      std::vector<bool> held(owned.size());
      for (std::size_t i = 0; i < owned.size(); ++i) held[i] = owned[i] != nullptr;
      for (std::size_t i : ModelsToDrop(held, last_chosen, options.models.max_loaded, options.learn)) owned[i].reset();
      owned[m] = std::make_unique<TexturedModel>(LoadTexturedModel(models[m].path, 8, threads));
      ++rep.model_loads;
      if (models.size() > 1) spdlog::info("detect: texture model {} read ({})", m, models[m].path.string());
    }
    return owned[m].get();
  };
  rep.method = options.method;
  if (!out.empty() && options.overlay_every > 0) {
    std::error_code ec;
    std::filesystem::create_directories(out / "overlays", ec);
    if (ec) throw FileError((out / "overlays").string(), "cannot create the folder: " + ec.message());
  }

  // Everything runs in the frame of the model (3d) or of the cameras (2d); detections are reported in the
  // dataset's world frame.
  const Eigen::Vector3d work_origin = three_d ? models[0].summary.origin : cameras.origin;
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
  {
    // The frames searched (every frame_step-th) decide whether they can be tracked.
    std::vector<double> times;
    for (std::size_t i = 0; i < frames.size(); i += std::size_t(options.frame_step)) times.push_back(frames[i].first->time_s);
    std::string warning;
    options = TrackingForFrameTimes(options, times, &warning);
    if (!warning.empty()) {
      spdlog::warn("detect: {}", warning);
      rep.warnings.push_back(warning);
    }
  }
  // Ground plane for geolocating where the range is unknown (2d, or off the model).
  double ground_z = cameras.terrain_z ? *cameras.terrain_z - (work_origin.z() - cameras.origin.z()) : 0.0;
  if (!cameras.terrain_z) {
    std::vector<Rigid3d> poses;
    for (const auto& f : frames) poses.push_back(f.second);
    const StareFit fit = FitStareGround(poses, -500, 4000);
    if (std::isfinite(fit.spread_m)) ground_z = fit.ground_z;
  }

  // Blobs down to track.weak_factor of the threshold, the weaker ones marked: they may only extend
  // confirmed tracks, and are dropped when not tracking. Extracted from the lower of the two classes'
  // thresholds, each class's blobs under its own share of it are dropped once classed.
  const double weak_factor = options.track.enabled ? options.track.weak_factor : 1.0;
  BlobOptions blob_options = options.blobs;
  blob_options.threshold = std::min(options.blobs.threshold, options.blobs.DismountThreshold());
  if (weak_factor < 1) {
    blob_options.threshold *= weak_factor;
    blob_options.grow_threshold = std::min(blob_options.grow_threshold, blob_options.threshold);
    // Saturation is judged on the frame's candidates at the threshold (below; after the size and shape
    // filters, where ExtractBlobs counts before them); the weak ones get four times the room of their own.
    blob_options.max_blobs = int(std::min<std::int64_t>(std::int64_t(options.blobs.max_blobs) * 4, 1 << 30));
  }
  const RayGrid rays(cameras.intrinsics);
  Baseline2d baseline(options.baseline);
  std::vector<int> learned_since_stats(models.size(), 0);
  if (three_d) rep.frames_per_model.assign(models.size(), 0);
  MoverConfirmation confirm(options);
  // Overlays wait until the tracks through their frame can have been confirmed.
  const int overlay_delay = MoverTracker::MaxReportDelayFrames(options.track);
  struct PendingOverlay {
    std::int64_t frame;
    int queued_at;  // `processed` when it was queued
    cv::Mat grey;
    cv::Mat structure_px;  // StructureShaftPixels
  };
  std::deque<PendingOverlay> pending_overlays;
  std::map<std::int64_t, std::size_t> frame_report;  // frame id -> index in rep.frames
  auto write_overlay = [&](const PendingOverlay& p) {
    std::vector<Detection> of_frame;
    for (const Detection& d : result.detections)
      if (d.frame == p.frame) of_frame.push_back(d);
    WriteImage(out / "overlays" / fmt::format("frame_{}.png", p.frame), OverlayPicture(p.grey, of_frame, p.structure_px));
  };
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
    TexturedModel* model = nullptr;
    if (three_d) {  // reading a model from its file is input, as reading the image is: not timed
      fr.view_azimuth_deg = ViewAzimuthDeg(pose);
      fr.model = int(ChooseModelForView(model_azimuths, fr.view_azimuth_deg, options.models));
      model = model_at(std::size_t(fr.model), std::int64_t(k));
    }
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<Detection> dets;
    cv::Mat range, changed, shaft_px, search_z;  // search_z: the change image for the faint and guided searches
    std::vector<TrackPrediction> predictions;  // 3d, tracked: where confirmed moving tracks expect their movers now
    if (three_d) {
      const RenderedView view = RenderPerspective(*model->scene, model->surface(), rays, pose, {true, false, true}, arena);
      fr.render_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      cv::Mat grey;
      grey8.convertTo(grey, CV_32F);
      ModelChange change;
      arena.execute([&] { change = ChangeAgainstModel(grey, view, options.model); });
      fr.gain = change.gain, fr.offset = change.offset, fr.normalised = change.normalised;
      if (options.structure_mask_radius_m > 0) {
        std::vector<StructureShaft> shafts;
        for (const UnmodelledStructure& u : confirm.Structures())  // dataset frame; the model renders in the work frame
          shafts.push_back({u.at - to_dataset.head<2>(), ground_z - kShaftBelowGroundM,
                            ground_z + u.max_height_m + options.structure_mask_top_m, options.structure_mask_radius_m});
        if (!shafts.empty()) {
          // Not searched. (Letting their blobs only extend confirmed tracks instead kept the band tracks confirmed
          // before the structure was found, and no car lost behind a stack was kept.)
          shaft_px = StructureShaftPixels(shafts, rays, pose, view.range);
          change.z.setTo(std::numeric_limits<float>::quiet_NaN(), shaft_px);
          fr.structure_px = cv::countNonZero(shaft_px);
        }
      }
      if (options.track.enabled) predictions = confirm.Predictions(rec.time_s);
      std::vector<Eigen::Vector2d> predicted;  // the same in the work frame, for splitting merged cars
      for (const TrackPrediction& p : predictions) predicted.push_back((p.world - to_dataset).head<2>());
      dets = ExtractBlobs(change.z, view.range, rays, pose, ground_z, blob_options, rec.id, &fr.blobs, &predicted);
      range = view.range;
      if (options.track.guided_snr > 0 || options.blobs.faint_snr > 0) search_z = change.z;
      if (options.learn && options.learn_exclude_z > 0) {
        // Movers (and whatever else changed) stay out of the background; NaN compares false: learned.
        const cv::Mat abs_z = cv::abs(change.z);
        changed = abs_z >= options.learn_exclude_z;
        cv::dilate(changed, changed, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(5, 5)));
      }
      if (options.learn && !shaft_px.empty()) {  // the structure is not the surface the model renders there
        if (changed.empty()) changed = shaft_px;
        else changed |= shaft_px;
      }
      bool sees_model = false;
      for (int r = 0; r < view.mask.rows && !sees_model; ++r)
        sees_model = std::memchr(view.mask.ptr(r), kTexelObserved, std::size_t(view.mask.cols)) ||
                     std::memchr(view.mask.ptr(r), kTexelGuessed, std::size_t(view.mask.cols));
      if (!sees_model) fr.skipped = "outside the model";
    } else {
      const Baseline2dFrame b = baseline.Push(grey8);
      if (b.z.empty()) fr.skipped = b.inliers == 0 && processed > 0 ? "registration lost; history restarted" : "background history filling";
      else dets = ExtractBlobs(b.z, cv::Mat(), rays, pose, ground_z, blob_options, rec.id, &fr.blobs);
    }
    fr.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (three_d && options.learn) {
      model->model->AddFrame(rec.id, image, rays, pose, *model->scene, TextureSampling{}, arena, changed);
      model_azimuths[std::size_t(fr.model)].push_back(fr.view_azimuth_deg);
      int& since = learned_since_stats[std::size_t(fr.model)];
      if (++since >= 10) model->stats = model->model->Stats(8, arena), since = 0;
    }
    const auto t_track = std::chrono::steady_clock::now();  // the faint and guided searches, and the tracking
    for (Detection& d : dets)
      d.world += to_dataset, d.eye += to_dataset, d.ground_z += to_dataset.z(), d.weak = d.score < options.blobs.ThresholdFor(d.cls);
    std::erase_if(dets, [&](const Detection& d) { return d.score < weak_factor * options.blobs.ThresholdFor(d.cls); });
    // Changes no blob holds: faint candidates for a fast track (weak: never reported without one).
    if (three_d && !search_z.empty() && options.track.enabled && options.blobs.faint_snr > 0) {
      std::vector<Detection> blobs_here = dets;  // the work frame, as the z image's rays
      for (Detection& d : blobs_here) d.world -= to_dataset;
      // Only a blob a car's track could take holds a car (a lower dismount threshold's blob may be weaker).
      const double car_floor = weak_factor * options.blobs.ThresholdFor("vehicle");
      std::vector<Detection> faint;
      arena.execute([&] { faint = FaintDetections(search_z, range, rays, pose, ground_z, options.blobs, blobs_here, rec.id, car_floor); });
      for (Detection& d : faint) {
        d.world += to_dataset, d.eye += to_dataset, d.ground_z += to_dataset.z();
        dets.push_back(d);
      }
    }
    // A confirmed track that no candidate continues: its faint mover, searched where it is expected.
    if (three_d && !search_z.empty() && options.track.enabled && options.track.guided_snr > 0) {
      for (const TrackPrediction& p : predictions) {
        const double floor = weak_factor * options.blobs.ThresholdFor(p.cls);  // below it the track cannot take a blob (MoverTracker)
        if (std::any_of(dets.begin(), dets.end(), [&](const Detection& d) {
              return (d.faint || d.score >= floor) && (d.world - p.world).head<2>().norm() <= p.gate_m;
            }))
          continue;
        const bool vehicle = p.cls == "vehicle";
        const Eigen::Vector2d heading = p.velocity.norm() > 1e-6 ? Eigen::Vector2d(p.velocity.normalized()) : Eigen::Vector2d(1, 0);
        std::optional<Detection> g = GuidedDetection(search_z, range, rays, pose, ground_z, p.world - to_dataset, heading,
                                                     vehicle ? kGuidedVehicleLengthM : kGuidedDismountSizeM,
                                                     vehicle ? kGuidedVehicleWidthM : kGuidedDismountSizeM, std::min(p.gate_m, options.track.guided_radius_m),
                                                     options.track.guided_snr, vehicle ? options.blobs.grow_threshold : kEveryPixel, rec.id);
        if (!g) continue;
        g->world += to_dataset, g->eye += to_dataset, g->ground_z += to_dataset.z();
        g->cls = p.cls, g->weak = true, g->for_track = p.track;
        dets.push_back(*g);
      }
    }
    fr.candidates = int(std::count_if(dets.begin(), dets.end(), [](const Detection& d) { return !d.weak; }));
    if (fr.candidates > options.blobs.max_blobs) fr.blobs.saturated = true, fr.candidates = 0, dets.clear();
    rep.candidates += std::size_t(fr.candidates);
    if (k + std::size_t(options.frame_step) >= frames.size()) confirm.StreamEndsWithNextPush();  // (not if that frame is skipped)
    dets = confirm.Push(rec.id, rec.time_s, std::move(dets), &fr.stationary);
    fr.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t_track).count();
    if (fr.blobs.saturated) rep.warnings.push_back(fmt::format("frame {}: more than {} blobs (a global change?); nothing reported", rec.id, options.blobs.max_blobs));
    if (fr.skipped.empty()) {
      if (three_d) ++rep.frames_per_model[std::size_t(fr.model)];
      rep.seconds += fr.seconds, rep.render_seconds += fr.render_seconds;
      rep.megapixels += grey8.total() / 1e6;
    }
    result.detections.insert(result.detections.end(), dets.begin(), dets.end());
    if (!out.empty() && options.overlay_every > 0 && processed % options.overlay_every == 0 && fr.skipped.empty()) {
      pending_overlays.push_back({rec.id, processed, grey8.clone(), shaft_px});
      if (three_d && options.depth_pictures) WriteImage(out / "overlays" / fmt::format("depth_{}.png", rec.id), DepthPicture(range));
    }
    while (!pending_overlays.empty() && processed - pending_overlays.front().queued_at >= overlay_delay) {
      write_overlay(pending_overlays.front());
      pending_overlays.pop_front();
    }
    ++processed;
    frame_report[rec.id] = rep.frames.size();
    rep.frames.push_back(fr);
    progress.Advance();
  }
  progress.Finish();
  std::stable_sort(result.detections.begin(), result.detections.end(), [](const Detection& a, const Detection& b) { return a.frame < b.frame; });
  for (const PendingOverlay& p : pending_overlays) write_overlay(p);
  result.tracks = confirm.ConfirmedTracks();
  // Reported at the targets' centres, not where their rays meet the ground behind them.
  auto centre_height = [&](const std::string& cls) { return cls == "dismount" ? options.dismount_centre_height_m : options.vehicle_centre_height_m; };
  for (Detection& d : result.detections) d.world = CentreOnRay(d.world, d.eye, centre_height(d.cls));
  for (Track& t : result.tracks)
    for (std::size_t i = 0; i < t.points.size() && i < t.eyes.size(); ++i) t.points[i] = CentreOnRay(t.points[i], t.eyes[i], centre_height(t.cls));
  rep.tracks = result.tracks.size();
  result.structures = confirm.Structures();
  rep.unmodelled_structures = result.structures.size();
  for (const Detection& d : result.detections) {
    FrameReport& f = rep.frames[frame_report.at(d.frame)];
    ++f.detections, ++(d.cls == "vehicle" ? f.vehicles : f.dismounts), f.interpolated += d.interpolated, f.guided += d.for_track >= 0, f.faint += d.faint;
    ++rep.detections, ++(d.cls == "vehicle" ? rep.vehicles : rep.dismounts), rep.interpolated += d.interpolated, rep.guided += d.for_track >= 0,
        rep.faint += d.faint;
  }
  rep.megapixels_per_second = rep.seconds > 0 ? rep.megapixels / rep.seconds : 0;
  spdlog::info("detect ({}): {} detections ({} vehicles, {} dismounts) in {} frames, {:.1f} Mpx/s", rep.method,
               rep.detections, rep.vehicles, rep.dismounts, processed, rep.megapixels_per_second);
  return result;
}

Eigen::Vector3d CentreOnRay(const Eigen::Vector3d& world, const Eigen::Vector3d& eye, double height_m) {
  const double above = eye.z() - world.z();  // NaN (no eye) compares false
  if (!(height_m > 0 && above > height_m)) return world;
  return world + (eye - world) * (height_m / above);
}

namespace {
// Files written before tracking have no `track` column; they still read.
constexpr const char* kDetectionsHeader = "frame,u,v,score,class,lon,lat,alt,x,y,z,area_m2,length_m,width_m,polarity";
// track from 2026-12-15, interpolated from 2026-12-23, guided from 2026-12-24, faint from 2026-12-25
constexpr const char* kTrackColumns = ",track,interpolated,guided,faint";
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
    if (f.size() < 15 || f.size() > 19) throw FileError(path.string(), fmt::format("row {}: {} fields, expected 19 (15 to 18 in older files)", row, f.size()));
    try {
      Detection d;
      d.frame = std::stoll(f[0]), d.u = std::stod(f[1]), d.v = std::stod(f[2]), d.score = std::stod(f[3]), d.cls = f[4];
      d.world = Eigen::Vector3d(std::stod(f[8]), std::stod(f[9]), std::stod(f[10])) - origin;
      d.area_m2 = std::stod(f[11]), d.length_m = std::stod(f[12]), d.width_m = std::stod(f[13]);
      d.bright = f[14] == "bright";
      if (f.size() >= 16) d.track = std::stoll(f[15]);
      if (f.size() >= 17) d.interpolated = f[16] == "1";
      if (f.size() >= 18 && f[17] == "1") d.for_track = d.track;
      if (f.size() == 19) d.faint = f[18] == "1";
      out.push_back(d);
    } catch (const std::exception&) {
      throw FileError(path.string(), fmt::format("row {}: not numbers where numbers belong", row));
    }
  }
  return out;
}

std::vector<UnmodelledStructure> ReadStructuresGeoJson(const std::filesystem::path& path, const Dataset& ds) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(ReadFileText(path));
  } catch (const nlohmann::json::exception& e) {
    throw FileError(path.string(), std::string("not JSON: ") + e.what());
  }
  if (!j.is_object() || j.value("type", "") != "FeatureCollection" || !j.contains("features") || !j["features"].is_array())
    throw FileError(path.string(), "not a GeoJSON FeatureCollection (wami detect's structures.geojson)");
  std::vector<UnmodelledStructure> out;
  const ProjectedCrs crs(ds.crs);
  for (std::size_t i = 0; i < j["features"].size(); ++i) {
    const nlohmann::json& f = j["features"][i];
    const auto number = [&](const char* key) {
      if (!f.is_object() || !f.contains("properties") || !f["properties"].is_object() || !f["properties"].contains(key) ||
          !f["properties"][key].is_number() || !std::isfinite(f["properties"][key].get<double>()))
        throw FileError(path.string(), fmt::format("feature {}: no number property \"{}\"", i, key));
      return f["properties"][key].get<double>();
    };
    UnmodelledStructure u;
    const Eigen::Vector2d xy(number("x"), number("y"));
    u.at = xy - ds.origin.head<2>();
    u.features = int(std::clamp(number("features"), 1.0, 1e6));
    u.min_height_m = number("min_height_m"), u.max_height_m = number("max_height_m");
    // x, y are in the CRS of the run that wrote them: its lon, lat must land there in this dataset's CRS.
    const nlohmann::json& g = f.value("geometry", nlohmann::json());
    if (!g.is_object() || g.value("type", "") != "Point" || !g.contains("coordinates") || !g["coordinates"].is_array() ||
        g["coordinates"].size() < 2 || !g["coordinates"][0].is_number() || !g["coordinates"][1].is_number())
      throw FileError(path.string(), fmt::format("feature {}: no Point geometry (lon, lat)", i));
    const Eigen::Vector3d p = crs.ProjectedFromGeodetic(
        Geodetic::FromDegrees(g["coordinates"][1].get<double>(), g["coordinates"][0].get<double>(), ds.origin.z()));
    const double off = (p.head<2>() - xy).norm();
    if (!(off <= 1.0))
      throw FileError(path.string(), fmt::format("feature {}: its x, y lie {:.0f} units from its lon, lat in this dataset's CRS ({}): "
                                                 "written for another CRS",
                                                 i, off, crs.name()));
    out.push_back(u);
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
  csv << kDetectionsHeader << kTrackColumns << "\n";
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
                          {"width_m", d.width_m}, {"polarity", polarity}, {"track", d.track}, {"interpolated", d.interpolated},
                          {"guided", d.for_track >= 0}, {"faint", d.faint}}}});
    csv << fmt::format("{},{:.2f},{:.2f},{:.2f},{},{:.8f},{:.8f},{:.2f},{:.3f},{:.3f},{:.3f},{:.2f},{:.2f},{:.2f},{},{},{},{},{}\n", d.frame, d.u,
                       d.v, d.score, d.cls, lon, lat, g.height, p.x(), p.y(), p.z(), d.area_m2, d.length_m, d.width_m, polarity, d.track,
                       d.interpolated ? 1 : 0, d.for_track >= 0 ? 1 : 0, d.faint ? 1 : 0);
  }
  const nlohmann::ordered_json geojson = {{"type", "FeatureCollection"}, {"name", "wami detections"}, {"features", features}};
  WriteFileAtomic(out / "detections.geojson", geojson.dump(1) + "\n");
  WriteFileAtomic(out / "detections.csv", csv.str());
  nlohmann::ordered_json lines = nlohmann::ordered_json::array();
  for (const Track& t : result.tracks) {
    nlohmann::ordered_json coords = nlohmann::ordered_json::array();
    for (const Eigen::Vector3d& q : t.points) {
      const Geodetic g = crs.GeodeticFromProjected(q + ds.origin);
      coords.push_back({RadToDeg(g.lon), RadToDeg(g.lat), g.height});
    }
    if (coords.size() == 1) coords.push_back(coords[0]);  // a LineString needs two positions
    lines.push_back({{"type", "Feature"},
                     {"geometry", {{"type", "LineString"}, {"coordinates", coords}}},
                     {"properties",
                      {{"id", t.id}, {"class", t.cls}, {"speed_mps", t.speed_mps}, {"heading_deg", t.heading_deg},
                       {"first_frame", t.frames.front()}, {"last_frame", t.frames.back()}, {"detections", t.frames.size()},
                       {"mean_score", t.mean_score}}}});
  }
  const nlohmann::ordered_json tracks = {{"type", "FeatureCollection"}, {"name", "wami mover tracks"}, {"features", lines}};
  WriteFileAtomic(out / "tracks.geojson", tracks.dump(1) + "\n");
  nlohmann::ordered_json points = nlohmann::ordered_json::array();
  for (const UnmodelledStructure& u : result.structures) {
    const Eigen::Vector3d p(u.at.x() + ds.origin.x(), u.at.y() + ds.origin.y(), ds.origin.z());
    const Geodetic g = crs.GeodeticFromProjected(p);
    points.push_back({{"type", "Feature"},
                      {"geometry", {{"type", "Point"}, {"coordinates", {RadToDeg(g.lon), RadToDeg(g.lat)}}}},
                      {"properties",
                       {{"x", p.x()}, {"y", p.y()}, {"features", u.features}, {"min_height_m", u.min_height_m}, {"max_height_m", u.max_height_m}}}});
  }
  const nlohmann::ordered_json structures = {{"type", "FeatureCollection"}, {"name", "wami tall structures the model lacks"}, {"features", points}};
  WriteFileAtomic(out / "structures.geojson", structures.dump(1) + "\n");
  WriteFileAtomic(out / "detect_report.json", result.report.ToJson().dump(2) + "\n");
}

}  // namespace wami
