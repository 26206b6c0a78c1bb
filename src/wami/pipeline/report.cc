#include "wami/pipeline/report.h"

#include <fmt/format.h>

#include <opencv2/imgproc.hpp>
#include <algorithm>
#include <cmath>
#include <map>
#include <sstream>

#include "wami/core/error.h"
#include "wami/core/statistics.h"
#include "wami/core/file_util.h"
#include "wami/calibrate/navigation.h"
#include "wami/io/cameras_io.h"
#include "wami/io/image.h"
#include "wami/io/ply.h"
#include "wami/io/quicklook.h"
#include "wami/io/raster_io.h"
#include "wami/pipeline/mesh_view.h"

namespace wami {

namespace fs = std::filesystem;
using nlohmann::ordered_json;

std::string HtmlEscape(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

namespace {

// The calibrated focal length, with its 1-sigma where the adjustment's covariance gave one, and what the
// focal length check against the LIDAR (`lidar_focal`) found when it ran.
std::string FocalText(const ordered_json& calibrate) {
  const double f = calibrate["intrinsics"]["params"][0].get<double>();
  const bool checked = calibrate.contains("lidar_focal");
  if (checked && calibrate["lidar_focal"].value("applied", false)) {
    const auto& l = calibrate["lidar_focal"];
    const double scale = l["registration_scale"].get<double>(), sigma = l["registration_scale_1sigma"].get<double>();
    return fmt::format("{:.1f} +- {:.1f} px (the images' {:.1f} px over the scale {:.5f} +- {:.5f} of their first reconstruction "
                       "against the LIDAR)",
                       f, f * sigma, l["focal_first_px"].get<double>(), scale, sigma);
  }
  const std::string lidar_note = checked ? "; " + calibrate["lidar_focal"].value("note", std::string()) : std::string();
  if (calibrate.contains("bundle") && calibrate["bundle"].contains("uncertainty") &&
      calibrate["bundle"]["uncertainty"]["focal_px"].is_number())
    return fmt::format("{:.1f} +- {:.1f} px (1-sigma from the adjustment)", f, calibrate["bundle"]["uncertainty"]["focal_px"].get<double>()) +
           lidar_note;
  return fmt::format("{:.1f} px", f) + lidar_note;
}

struct Figure {
  std::string file;  // relative to the report
  std::string caption;
  int width = 0, height = 0;
};

// Copies a picture into report_files/ as PNG, at most `max_side` pixels a side. Missing or unreadable
// pictures are left out (the report says so) rather than failing the run.
std::optional<Figure> AddPicture(const fs::path& out, const fs::path& source, const std::string& name,
                                 const std::string& caption, int max_side = 900) {
  std::error_code ec;
  if (!fs::is_regular_file(source, ec)) return std::nullopt;
  cv::Mat image;
  try {
    image = ReadImage(source);
  } catch (const Error&) {
    return std::nullopt;
  }
  const double scale = std::min(1.0, double(max_side) / std::max(image.cols, image.rows));
  if (scale < 1.0) cv::resize(image, image, cv::Size(), scale, scale, cv::INTER_AREA);
  if (image.depth() != CV_8U) image.convertTo(image, CV_8U);
  const std::string file = "report_files/" + name + ".png";
  WriteImage(out / file, image);
  return Figure{file, caption, image.cols, image.rows};
}

std::string FigureHtml(const Figure& f) {
  return fmt::format("<figure><img src=\"{}\" width=\"{}\" height=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>\n",
                     HtmlEscape(f.file), f.width, f.height, HtmlEscape(f.caption), HtmlEscape(f.caption));
}

std::string Number(const ordered_json& v) {
  if (v.is_number_float()) {
    const double d = v.get<double>();
    return std::abs(d) >= 100 ? fmt::format("{:.0f}", d) : fmt::format("{:.3g}", d);
  }
  if (v.is_string()) return v.get<std::string>();
  return v.dump();
}

std::string Row(const std::string& key, const std::string& value) {
  return "<tr><th>" + HtmlEscape(key) + "</th><td>" + HtmlEscape(value) + "</td></tr>\n";
}

}  // namespace

std::string WriteRunReport(const fs::path& out, const RunReport& report, const Dataset& dataset,
                           const std::optional<fs::path>& sim_dir) {
  std::error_code ec;
  fs::create_directories(out / "report_files", ec);
  if (ec) throw FileError((out / "report_files").string(), "cannot create the folder: " + ec.message());

  std::ostringstream h;
  h << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n<title>wami run: "
    << HtmlEscape(dataset.name) << "</title>\n"
    << "<style>body{font-family:sans-serif;max-width:1900px;margin:2em auto;padding:0 1em;color:#222;background:#fafafa}"
       "h1{margin-bottom:0}p.sub{color:#666;margin-top:.2em}table{border-collapse:collapse;margin:1em 0}"
       "th,td{border:1px solid #ccc;padding:.3em .7em;text-align:left}th{background:#eee}"
       "td.done{color:#070}td.up{color:#057}td.later{color:#999}td.failed{color:#b00}"
       ".gallery{display:flex;flex-wrap:wrap;gap:1em}figure{margin:0;background:#fff;border:1px solid #ddd;padding:.5em}"
       "figure img{display:block;max-width:min(100%,620px);height:auto}figcaption{color:#444;font-size:.9em;margin-top:.3em;max-width:620px}"
       "</style></head><body>\n";
  h << "<h1>wami run: " << HtmlEscape(dataset.name) << "</h1>\n<p class=\"sub\">" << HtmlEscape(dataset.description)
    << "</p>\n";

  // Stages.
  h << "<h2>Stages</h2>\n<table><tr><th>stage</th><th>status</th><th>seconds</th><th>note</th></tr>\n";
  for (const StageRecord& s : report.stages) {
    const char* cls = s.status == "done" ? "done" : s.status == "up to date" ? "up" : s.status == "failed" ? "failed" : "later";
    h << "<tr><td>" << HtmlEscape(s.name) << "</td><td class=\"" << cls << "\">" << HtmlEscape(s.status) << "</td><td>"
      << (s.seconds > 0 ? fmt::format("{:.1f}", s.seconds) : std::string("")) << "</td><td>" << HtmlEscape(s.note)
      << "</td></tr>\n";
  }
  h << "</table>\n<p>Total " << fmt::format("{:.1f}", report.total_seconds) << " s, peak memory "
    << fmt::format("{:.0f}", report.peak_memory_mb) << " MB. Dataset: "
    << HtmlEscape(report.dataset_path) << "</p>\n";

  // The collection.
  h << "<h2>Collection</h2>\n<table>\n";
  h << Row("frames", std::to_string(dataset.frames.size())) << Row("cameras", std::to_string(dataset.cameras.size()))
    << Row("CRS", dataset.crs) << Row("origin", fmt::format("{:.3f}, {:.3f}, {:.3f}", dataset.origin.x(), dataset.origin.y(), dataset.origin.z()));
  if (!dataset.frames.empty())
    h << Row("time span", fmt::format("{:.1f} s", dataset.frames.back().time_s - dataset.frames.front().time_s));
  for (const CameraRecord& c : dataset.cameras)
    h << Row("camera " + std::to_string(c.id), fmt::format("{} x {}, nominal focal {:.1f} px", c.intrinsics.width,
                                                           c.intrinsics.height, c.intrinsics.fx()));
  h << "</table>\n";
  for (const StageRecord& s : report.stages) {
    if (s.name != "simulate" || s.summary.empty()) continue;
    h << "<h3>Simulation</h3>\n<table>\n";
    for (auto it = s.summary.begin(); it != s.summary.end(); ++it) {
      if (it.key() == "out_dir" || it->is_object()) continue;
      h << Row(it.key(), Number(*it));
    }
    h << "</table>\n";
  }

  // Calibration, and against the simulator's truth where there is one.
  for (const StageRecord& s : report.stages) {
    if (s.name != "calibrate" || s.summary.empty() || !s.summary.contains("bundle")) continue;
    h << "<h3>Calibration</h3>\n<table>\n";
    h << Row("keyframes", Number(s.summary["keyframes"])) << Row("tracks", Number(s.summary["tracks"]))
      << Row("pairs matched", Number(s.summary["pairs_matched"]) + " of " + Number(s.summary["pairs_tried"]) + " (" +
                                  Number(s.summary["loop_closing_pairs"]) + " across the orbit)")
      << Row("reprojection RMS", Number(s.summary["bundle"]["initial_rms_px"]) + " px (metadata) -> " +
                                     Number(s.summary["bundle"]["final_rms_px"]) + " px")
      << Row("focal", FocalText(s.summary))
      << Row("k1", fmt::format("{:.3f}", s.summary["intrinsics"]["params"][4].get<double>()));
    if (s.summary.contains("terrain_model") && s.summary["terrain_model"]["cells_measured"].get<int>() > 0) {
      const auto& t = s.summary["terrain_model"];
      h << Row("terrain the views were warped onto",
               fmt::format("{} cells of {:.0f} m with a height of their own, z {:.0f} to {:.0f} m (the metadata's stare plane: {:.0f} m)",
                           Number(t["cells_measured"]), t["cell_m"].get<double>(), t["min_z"].get<double>(), t["max_z"].get<double>(),
                           s.summary["ground_z"].get<double>()));
    }
    if (s.summary.contains("between_keyframes")) {
      const auto& b = s.summary["between_keyframes"];
      h << Row("frames between keyframes", fmt::format("{} of {} resected against the tie points (median {:.0f} points, {:.2f} px RMS)",
                                                       Number(b["resected"]), Number(b["frames"]), b["median_points"].get<double>(),
                                                       b["median_rms_px"].get<double>()));
      if (s.summary.contains("loop_closure")) {
        const auto& l = s.summary["loop_closure"];
        h << Row("loop closure", fmt::format("{} tie points seen more than half the orbit apart, {:.2f} px RMS",
                                             Number(l["tracks"]), l["rms_px"].get<double>()));
      }
      if (s.summary.contains("centres_vs_gps")) {
        const auto& g = s.summary["centres_vs_gps"];
        h << Row("camera centres vs GPS", fmt::format("{:.2f} m RMS about a mean offset of ({:.1f}, {:.1f}, {:.1f}) m (worst {:.2f} m)",
                                                      g["rms_about_mean_m"].get<double>(), g["mean_offset_m"][0].get<double>(),
                                                      g["mean_offset_m"][1].get<double>(), g["mean_offset_m"][2].get<double>(),
                                                      g["max_about_mean_m"].get<double>()));
      }
      if (b.contains("tracked"))
        h << Row("frames the resection left", fmt::format("{} tracked through consecutive frames (median {:.0f} points, {:.2f} px RMS), "
                                                          "{} interpolated",
                                                          Number(b["tracked"]), b["tracked_median_points"].get<double>(),
                                                          b["tracked_median_rms_px"].get<double>(), Number(b["interpolated"])));
    }
    if (sim_dir) {
      try {
        const auto truth = ordered_json::parse(ReadFileText(*sim_dir / "truth" / "truth.json"));
        const double f_true = truth["camera"]["params"][0], f_meta = dataset.cameras.at(0).intrinsics.fx();
        const double f_est = s.summary["intrinsics"]["params"][0];
        h << Row("focal vs truth", fmt::format("{:+.3f} % (metadata {:+.3f} %)", 100 * (f_est / f_true - 1),
                                               100 * (f_meta / f_true - 1)))
          << Row("k1 vs truth", fmt::format("{:.3f} (true {:.3f})", s.summary["intrinsics"]["params"][4].get<double>(),
                                            truth["camera"]["params"][4].get<double>()));
        // Attitude and boresight errors of the calibrated cameras and of the metadata's.
        const auto cams = ordered_json::parse(ReadFileText(out / "calibrate" / "cameras.json"));
        const double to_deg = 180.0 / M_PI;
        const Eigen::Matrix3d true_mount = Matrix3FromJson(truth["body_from_camera"]);
        const double bore = Eigen::AngleAxisd(Matrix3FromJson(cams["body_from_camera"]).transpose() * true_mount).angle() * to_deg;
        const double bore_meta =
            Eigen::AngleAxisd(dataset.cameras.at(0).mount.BodyFromCamera().transpose() * true_mount).angle() * to_deg;
        const ProjectedCrs crs(dataset.crs);
        std::vector<double> est, meta;
        for (const auto& f : cams["frames"]) {
          const int k = f["frame"];
          const Rigid3d t = PoseFromJson(truth["frames"][k]["cam_from_world"]);
          est.push_back(RotationAngle(PoseFromJson(f["cam_from_world"]).rotation, t.rotation) * to_deg);
          const Rigid3d m = CamFromWorldFromNavigation(*dataset.frames[k].gps_ins,
                                                       dataset.cameras[0].mount.BodyFromCamera(), crs, dataset.origin);
          meta.push_back(RotationAngle(m.rotation, t.rotation) * to_deg);
        }
        h << Row("boresight vs truth", fmt::format("{:.3f} deg (nominal mount {:.3f} deg)", bore, bore_meta));
        if (!est.empty())
          h << Row("attitude vs truth, every frame",
                 fmt::format("median {:.3f} deg, max {:.3f} deg (metadata: median {:.3f}, max {:.3f})", Median(est),
                             *std::max_element(est.begin(), est.end()), Median(meta),
                             *std::max_element(meta.begin(), meta.end())));
      } catch (const std::exception&) {
        // No readable truth: the comparison is left out.
      }
    }
    h << "</table>\n";
  }

  // Reconstruction, and against the simulator's truth where there is one.
  std::vector<Figure> recon_figures;
  // A stage's picture, when its file is there.
  auto recon_figure = [&](const fs::path& source, const std::string& name, const std::string& caption) {
    if (auto f = AddPicture(out, source, name, caption)) recon_figures.push_back(*f);
  };
  for (const StageRecord& s : report.stages) {
    if (s.name != "reconstruct" || s.summary.empty() || !s.summary.contains("points")) continue;
    h << "<h3>Reconstruction</h3>\n<table>\n";
    h << Row("reference frames", std::to_string(s.summary["references"].size()))
      << Row("points kept", Number(s.summary["points"]) + " of " + Number(s.summary["fusion"]["candidates"]) +
                                " pixels (" + Number(s.summary["fusion"]["dropped_uncertain"]) + " too uncertain, " +
                                Number(s.summary["fusion"]["dropped_inconsistent"]) + " inconsistent across views)")
      << Row("mesh", Number(s.summary["mesh_vertices"]) + " vertices, " + Number(s.summary["mesh_faces"]) + " faces")
      << Row("throughput", fmt::format("{:.2f} input Mpx/s", s.summary["megapixels_per_second"].get<double>()));
    if (s.summary.contains("vs_truth")) {
      const auto& v = s.summary["vs_truth"]["lidar_like"];
      h << Row("mesh vs truth (LIDAR-like points)",
               fmt::format("median {:.2f} m, mean {:.2f} m, 90 % within {:.2f} m ({} points)", v["median_m"].get<double>(),
                           v["mean_m"].get<double>(), v["p90_m"].get<double>(), v["count"].get<std::size_t>()));
      for (auto it = s.summary["vs_truth"]["by_class"].begin(); it != s.summary["vs_truth"]["by_class"].end(); ++it)
        h << Row("&nbsp;&nbsp;" + it.key(), fmt::format("median {:.2f} m, mean {:.2f} m ({} points)", (*it)["median_m"].get<double>(),
                                                 (*it)["mean_m"].get<double>(), (*it)["count"].get<std::size_t>()));
      if (s.summary["vs_truth"].contains("inside_dem_le90")) {
        const auto& c = s.summary["vs_truth"]["inside_dem_le90"];
        h << Row("truth points within the DEM's LE90 (dem_le90.tif)",
                 fmt::format("{:.1f} % (ideal 90 %; cells with points {:.1f} %, hole-filled {:.1f} %), in the cameras' frame, "
                             "before georegistration",
                             100 * c["all"].get<double>(), 100 * c["measured_cells"].get<double>(),
                             100 * c["hole_filled_cells"].get<double>()));
      }
    }
    h << "</table>\n";
    try {
      WriteImage(out / "reconstruct" / "dem_quicklook.png", ColourDem(ReadRaster(out / "reconstruct" / "dem.tif")));
      recon_figure(out / "reconstruct" / "dem_quicklook.png", "dem", "Reconstructed DEM, height-coloured with hillshade");
      const TriangleMesh mesh = ReadPlyMesh(out / "reconstruct" / "mesh.ply");
      WriteImage(out / "reconstruct" / "mesh_view.png", RenderMeshView(mesh, 210, 40, 900));
      recon_figure(out / "reconstruct" / "mesh_view.png", "mesh_view",
                   "Reconstructed mesh seen from the south-south-west, 40 deg up");
      std::vector<fs::path> depth_pictures;
      std::error_code ec;
      for (const auto& e : fs::directory_iterator(out / "reconstruct" / "depth", ec))
        if (e.path().extension() == ".png") depth_pictures.push_back(e.path());
      std::sort(depth_pictures.begin(), depth_pictures.end());
      if (!depth_pictures.empty())
        recon_figure(depth_pictures.front(), "reconstruct_depth",
                     "A reference frame's depth map (posterior mode) and its vertical 90 % error");
    } catch (const Error&) {
      // Products missing or unreadable: the pictures are left out.
    }
  }

  // Texture model, and its true ortho against the simulator's where there is one.
  for (const StageRecord& s : report.stages) {
    if (s.name != "texture" || s.summary.empty() || !s.summary.contains("texels")) continue;
    h << "<h3>Texture model</h3>\n<table>\n";
    h << Row("texels", fmt::format("{} of {:.2f} m on {} triangles ({:.0f} MB)", Number(s.summary["texels"]),
                                   s.summary["texel_size_m"].get<double>(), Number(s.summary["triangles"]),
                                   s.summary["model_bytes"].get<double>() / 1e6))
      << Row("surface seen", fmt::format("{:.1f} % (plus {:.1f} % filled from neighbours); median {} views per texel",
                                         100 * s.summary["observed_area_fraction"].get<double>(),
                                         100 * s.summary["filled_area_fraction"].get<double>(),
                                         Number(s.summary["median_observations"])))
      << Row("median spread", fmt::format("{:.2f} grey levels (robust 1-sigma per texel)", s.summary["median_spread_grey"].get<double>()))
      << Row("throughput", fmt::format("{:.1f} input Mpx/s over {} frames", s.summary["megapixels_per_second"].get<double>(),
                                       Number(s.summary["frames_added"])));
    if (s.summary.contains("true_ortho_vs_truth") && s.summary["true_ortho_vs_truth"].contains("median_abs_grey")) {
      const auto& v = s.summary["true_ortho_vs_truth"];
      h << Row("true ortho vs truth ortho",
               fmt::format("median |error| {:.2f}, RMS {:.2f} grey levels after gain/offset, over {:.0f} % of the tile "
                           "(before georegistration: the metadata frame's datum offset shows here)",
                           v["median_abs_grey"].get<double>(), v["rms_grey"].get<double>(), 100 * v["covered_fraction"].get<double>()));
      if (v.contains("by_class"))
        for (auto it = v["by_class"].begin(); it != v["by_class"].end(); ++it)
          h << Row("&nbsp;&nbsp;" + it.key(), fmt::format("spread {:.2f}, |error| {:.2f} grey levels (medians)",
                                                   (*it)["median_spread_grey"].get<double>(), (*it)["median_abs_error_grey"].get<double>()));
    }
    h << "</table>\n";
    recon_figure(out / "texture" / "oblique.png", "texture_oblique",
                 "Textured model (expected grey level per texel) from the south-south-west, 45 deg up");
    recon_figure(out / "texture" / "ortho.png", "texture_ortho", "True orthophoto rendered from the textured model");
  }

  // Georegistration to the reference LIDAR (and ortho).
  for (const StageRecord& s : report.stages) {
    if (s.name != "georegister" || s.summary.empty() || !s.summary.contains("georegister_3d")) continue;
    const auto& g = s.summary["georegister_3d"];
    const auto& t = g["transform"];
    const double mpu = t["metres_per_unit"].get<double>();
    // A registration's errors against a truth, as evaluate writes them (TransformDifference).
    auto errors = [](const auto& e) {
      return fmt::format("{:.2f} m horizontal, {:.3f} m vertical RMS, {:.4f} deg, scale {:.1e}", e["horizontal_rms_m"].template get<double>(),
                         e["vertical_rms_m"].template get<double>(), e["rotation_deg"].template get<double>(),
                         e["scale_error"].template get<double>());
    };
    auto ortho_shift = [](const auto& e) {
      return e.contains("ortho_shift_error_m") ? fmt::format("; ortho shift off by {:.2f} m", e["ortho_shift_error_m"].template get<double>())
                                               : std::string();
    };
    h << "<h3>Georegistration</h3>\n<table>\n";
    h << Row("model to reference", fmt::format("shift at the pivot ({:.2f}, {:.2f}, {:.2f}) m, rotation {:.4f} deg about up, "
                                               "tilts {:.4f} / {:.4f} deg, scale {:.6f}{}",
                                               t["translation_at_pivot"][0].get<double>() * mpu, t["translation_at_pivot"][1].get<double>() * mpu,
                                               t["translation_at_pivot"][2].get<double>() * mpu, t["rotation_deg"]["about_up"].get<double>(),
                                               t["rotation_deg"]["about_east"].get<double>(), t["rotation_deg"]["about_north"].get<double>(),
                                               t["scale"].get<double>(), t["low_confidence"].get<bool>() ? " <b>(low confidence)</b>" : ""))
      << Row("uncertainty (1-sigma, bootstrap)", fmt::format("{:.2f} m horizontal, {:.2f} m vertical RMS, {:.4f} deg, scale {:.1e}",
                                                             t["uncertainty_1sigma"]["horizontal_rms_m"].get<double>(),
                                                             t["uncertainty_1sigma"]["vertical_rms_m"].get<double>(),
                                                             t["uncertainty_1sigma"]["rotation_deg"].get<double>(),
                                                             t["uncertainty_1sigma"]["scale_error"].get<double>()))
      << Row("grids", fmt::format("{} overlapping cells of {:.1f} m, relief {:.1f} m; coarse peak ratio {:.2f}; after refinement "
                                  "{:.0f} % agree (robust sigma {:.2f} m)",
                                  Number(g["grids"]["overlap_cells"]), g["grids"]["spacing_m"].get<double>(), g["grids"]["relief_m"].get<double>(),
                                  g["search"]["peak_ratio"].get<double>(), 100 * g["refine"]["inlier_fraction"].get<double>(),
                                  g["refine"]["robust_sigma_m"].get<double>()))
      << Row("time", fmt::format("{:.2f} s (grids {:.2f}, search {:.2f}, refinement {:.2f}, bootstrap {:.2f})",
                                 g["seconds"]["total"].get<double>(), g["seconds"]["grids"].get<double>(),
                                 g["seconds"]["search"].get<double>() + g["seconds"]["local"].get<double>(),
                                 g["seconds"]["refine"].get<double>(), g["seconds"]["bootstrap"].get<double>()));
    if (s.summary.contains("georegister_2d")) {
      const auto& o = s.summary["georegister_2d"];
      h << Row("true ortho to reference ortho", fmt::format("shift ({:.2f}, {:.2f}) m, rotation {:.4f} deg, scale {:.6f}; {:.2f} m from the 3D result",
                                                           o["translation_m"][0].get<double>(), o["translation_m"][1].get<double>(),
                                                           o["rotation_deg"].get<double>(), o["scale"].get<double>(),
                                                           o.value("difference_from_3d_m", 0.0)));
    }
    if (s.summary.contains("vs_truth")) {
      const auto& v = s.summary["vs_truth"];
      h << Row("model frame vs truth", fmt::format("offset ({:.2f}, {:.2f}, {:.2f}) m, rotation {:.4f} deg, scale {:.6f} (the model's best fit to the true DSM)",
                                                  v["model_frame_offset_m"][0].get<double>(), v["model_frame_offset_m"][1].get<double>(),
                                                  v["model_frame_offset_m"][2].get<double>(), v["model_frame_rotation_deg"].get<double>(),
                                                  v["model_frame_scale"].get<double>()))
        << Row("registration vs truth", errors(v) + ortho_shift(v));
      if (v.contains("vs_calibrated_frame")) {
        const auto& f = v["vs_calibrated_frame"];
        h << Row("registration vs the calibrated frame",
                 errors(f) + ortho_shift(f) +
                     fmt::format(" (truth: where the cameras put things, the alignment that best explains their images; the model's shape "
                                 "lies {:.2f} m from it)",
                                 f["model_vs_frame_horizontal_rms_m"].get<double>()));
        if (f.contains("frame_registration")) {
          const auto& r = f["frame_registration"];
          h << Row("the cameras' registration vs the calibrated frame",
                   errors(r) + fmt::format(" ({}: what cameras_registered.json and the detections' positions are moved by)",
                                           s.summary["frame_registration"].value("from", std::string("3d"))));
        }
      }
    }
    h << Row("files", "georegister/transform.json, model_registered.ply, cameras_registered.json (and as krtd/, colmap/), grid_reference.tif (altitude, std, residual)");
    h << "</table>\n";
    recon_figure(out / "georegister" / "metric_surface.png", "georegister_metric",
                 "Georegistration metric (mutual information of the altitude and altitude-std grids) over the horizontal offset");
    recon_figure(out / "georegister" / "grids.png", "georegister_grids",
                 "Altitude and AltitudeStd grids of the model and of the reference LIDAR (paper Figure 4)");
    recon_figure(out / "georegister" / "residual.png", "georegister_residual",
                 "Reference LIDAR minus the registered model (blue: model higher, red: lower)");
  }

  // Accuracy against the reference LIDAR (paper Figure 5).
  for (const StageRecord& s : report.stages) {
    if (s.name != "evaluate" || s.summary.empty() || !s.summary.contains("lidar_to_mesh")) continue;
    const auto& l = s.summary["lidar_to_mesh"];
    const auto& d = l["distance"];
    h << "<h3>Mesh against the reference LIDAR</h3>\n<table>\n";
    h << Row("LIDAR points", fmt::format("{} of {} within the mesh's footprint ({} mesh{})", Number(l["evaluated"]), Number(l["lidar_points"]),
                                         s.summary.value("mesh_registered", false) ? "georegistered" : "not georegistered",
                                         s.summary.value("mesh_registered", false) ? "" : ": the datum offset counts"))
      << Row("distance to the mesh", fmt::format("median {:.2f} m, mean {:.2f} m, RMSE {:.2f} m (the paper: 0.74 / 1.26 m on CLIF 2006)",
                                                d["median_m"].get<double>(), d["mean_m"].get<double>(), d["rmse_m"].get<double>()))
      << Row("percentiles", fmt::format("16 % {:.2f}, 50 % {:.2f}, 84 % {:.2f}, 90 % {:.2f}, 95 % {:.2f} m", d["p16_m"].get<double>(),
                                        d["p50_m"].get<double>(), d["p84_m"].get<double>(), d["p90_m"].get<double>(), d["p95_m"].get<double>()))
      << Row("vertical (LIDAR - mesh)", fmt::format("median {:+.2f} m, |median| {:.2f} m, 90 % within {:.2f} m",
                                                    l["vertical_difference"]["median_m"].get<double>(), l["vertical_abs"]["median_m"].get<double>(),
                                                    l["vertical_abs"]["p90_m"].get<double>()))
      << Row("files", "evaluate/histogram.csv, error_map.tif, lidar_distances.las (distance and dz per point)");
    if (l.contains("distance_by_class")) {
      std::string classes;
      for (auto it = l["distance_by_class"].begin(); it != l["distance_by_class"].end(); ++it)
        classes += fmt::format("{}{} {:.2f} m ({} pts)", classes.empty() ? "" : ", ", it.key(), (*it)["median_m"].get<double>(),
                               Number((*it)["count"]));
      h << Row("by LIDAR class (median)", classes);
    }
    if (s.summary.contains("uncertainty")) {
      const auto& u = s.summary["uncertainty"]["pooled"];
      h << Row(std::string("depth uncertainty vs truth") + (s.summary["uncertainty"].value("georegistered", false) ? " (georegistered)" : ""),
               fmt::format("{:.1f} % of true depths inside the predicted 90 % intervals, LE90 holds {:.1f} %, CE90 {:.1f} %; "
                           "median |error| / sigma {:.2f} (0.67 if calibrated), over {} pixels",
                           100 * u["inside_depth_interval_90"].get<double>(), 100 * u["inside_le90"].get<double>(),
                           100 * u["inside_ce90"].get<double>(), u["median_normalised_error"].get<double>(), Number(u["pixels"])));
      std::string bins;
      for (const auto& b : u.value("by_predicted_le90", ordered_json::array()))
        bins += fmt::format("{}{} m: {} px, LE90 holds {:.0f} %", bins.empty() ? "" : "; ",
                            b["le90_to_m"].is_number()
                                ? fmt::format("{:g}-{:g}", b["le90_from_m"].get<double>(), b["le90_to_m"].get<double>())
                                : fmt::format("{:g} and more", b["le90_from_m"].get<double>()),
                            Number(b["pixels"]), 100 * b["inside_le90"].get<double>());
      if (s.summary["uncertainty"].contains("confident")) {
        const auto& c = s.summary["uncertainty"]["confident"];
        h << Row(fmt::format("confident pixels (LE90 <= {:g} m, what fusion keeps)", c["le90_at_most_m"].get<double>()),
                 fmt::format("{:.1f} % inside the 90 % intervals, LE90 holds {:.1f} %, median |error| / sigma {:.2f}, over {} pixels",
                             100 * c["inside_depth_interval_90"].get<double>(), 100 * c["inside_le90"].get<double>(),
                             c["median_normalised_error"].get<double>(), Number(c["pixels"])));
      }
      if (!bins.empty()) h << Row("by predicted LE90 (ideal: 90 % each)", bins);
    }
    if (s.summary.contains("dem")) {
      const auto& dm = s.summary["dem"];
      std::string classes;
      if (dm.contains("by_class"))
        for (auto it = dm["by_class"].begin(); it != dm["by_class"].end(); ++it)
          classes += fmt::format("{}{} {:.2f}", classes.empty() ? "" : ", ", it.key(), (*it)["median_m"].get<double>());
      h << Row(std::string("DEM vs true DSM") + (dm.value("georegistered", false) ? " (georegistered)" : ""),
               fmt::format("median |error| {:.2f} m, RMSE {:.2f} m, signed median {:+.2f} m; by class (median |error|, m): {}",
                           dm["abs_error"]["median_m"].get<double>(), dm["abs_error"]["rmse_m"].get<double>(),
                           dm["signed_error"]["median_m"].get<double>(), classes));
    }
    if (s.summary.contains("cameras")) {
      const auto& c = s.summary["cameras"];
      h << Row("calibrated cameras vs truth",
               fmt::format("relative registration median {:.2f} px (90 % {:.2f} px; {:.2f} px aligned by the centres alone); centres "
                           "{:.2f} m median ({:.2f} m after a similarity); attitude {:.3f} deg median; focal {:+.3f} %{}",
                           c["relative_registration_px"]["median_m"].get<double>(), c["relative_registration_px"]["p90_m"].get<double>(),
                           c.contains("relative_registration_centres_aligned_px")
                               ? c["relative_registration_centres_aligned_px"]["median_m"].get<double>()
                               : c["relative_registration_px"]["median_m"].get<double>(),
                           c["centre_error_m"]["median_m"].get<double>(), c["centre_error_after_similarity_m"]["median_m"].get<double>(),
                           c["attitude_error_deg"]["median_m"].get<double>(), c["focal_error_percent"].get<double>(),
                           c.contains("boresight_error_deg") ? fmt::format("; boresight {:.3f} deg", c["boresight_error_deg"].get<double>()) : std::string()));
      if (c.contains("boresight_vs_ins_deg"))
        h << Row("boresight as a collection can see it",
                 fmt::format("{:.3f} deg from the mount the true cameras have relative to the INS records (the true mount turned by this "
                             "collection's constant INS error, {:.3f} deg, which no single collection separates from the mount); pointing "
                             "error of the frames {:.3f} deg median",
                             c["boresight_vs_ins_deg"].get<double>(), c["ins_constant_error_deg"].get<double>(),
                             c["pointing_error_deg"]["median_m"].get<double>()));
    }
    if (s.summary.contains("cameras_registered")) {
      const auto& c = s.summary["cameras_registered"];
      const auto& f = c["estimated_frame_vs_true_images"];
      h << Row("georegistered cameras vs truth",
               fmt::format("their frame {:.4f} deg and {:.1e} of scale from the true one (the images' alignment); centres {:.2f} m median "
                           "with no alignment{}",
                           f["rotation_deg"].get<double>(), std::abs(f["scale"].get<double>() - 1), c["centre_error_m"]["median_m"].get<double>(),
                           c.contains("boresight_vs_ins_deg")
                               ? fmt::format("; their mount, re-estimated in the reference's frame, {:.4f} deg from the true one relative to the INS records",
                                             c["boresight_vs_ins_deg"].get<double>())
                               : std::string()));
    }
    h << "</table>\n";
    recon_figure(out / "evaluate" / "histogram.png", "lidar_histogram",
                 "Distances from the LIDAR points to the mesh (paper Figure 5)");
    recon_figure(out / "evaluate" / "error_map.png", "lidar_error_map", "Median LIDAR-to-mesh distance per 2 m cell");
    recon_figure(out / "evaluate" / "dem_error.png", "dem_error",
                 "DEM minus the true DSM, -2 (blue) .. +2 m (red); grey: no DEM");
    recon_figure(out / "evaluate" / "uncertainty_calibration.png", "uncertainty_calibration",
                 "How often the truth falls inside the depth maps' predicted intervals (diagonal: calibrated)");
  }

  // Moving target detection, and against the simulator's movers where there are some.
  for (const StageRecord& s : report.stages) {
    if (s.name != "detect" || s.summary.empty() || !s.summary.contains("detections")) continue;
    h << "<h3>Moving target detection</h3>\n<table>\n";
    h << Row("detections", fmt::format("{} in {} frames ({} vehicles, {} dismounts) on {} mover tracks, {} of them a track's "
                                       "interpolated position on a frame it missed, {} a faint change its track's guided search "
                                       "found and {} a faint change no blob held that a fast track took; {} changes before tracking",
                                       Number(s.summary["detections"]), Number(s.summary["frames_processed"]),
                                       Number(s.summary["vehicles"]), Number(s.summary["dismounts"]),
                                       Number(s.summary.value("tracks", ordered_json(0))),
                                       Number(s.summary.value("interpolated", ordered_json(0))),
                                       Number(s.summary.value("guided", ordered_json(0))),
                                       Number(s.summary.value("faint", ordered_json(0))),
                                       Number(s.summary.value("candidates", ordered_json(0)))))
      << Row("throughput", fmt::format("{:.1f} Mpx/s, model render included", s.summary["megapixels_per_second"].get<double>()))
      << Row("files", "detect/detections.geojson, detect/tracks.geojson and detect/structures.geojson (tall structures the model lacks; QGIS), "
                      "detect/detections.csv");
    if (s.summary.value("unmodelled_structures", 0) > 0)
      h << Row("model", fmt::format("{} tall structures the model lacks, found from their parallax (detect/structures.geojson): where "
                                    "the reconstruction missed something",
                                    Number(s.summary["unmodelled_structures"])));
    // Run-wide warnings (tracking turned off, frames without a camera), not the per-frame ones.
    if (s.summary.contains("warnings"))
      for (const auto& w : s.summary["warnings"])
        if (w.is_string() && w.get<std::string>().rfind("frame ", 0) != 0) h << Row("note", w.get<std::string>());
    if (s.summary.contains("vs_truth")) {
      const auto& v = s.summary["vs_truth"];
      h << Row("vs truth (moving, half visible)",
               fmt::format("Pd vehicles {:.2f} ({} targets), dismounts {:.2f} ({}); {:.1f} false alarms per frame "
                           "({:.0f} per km^2{}); precision {:.2f}, recall {:.2f}",
                           v["pd_vehicle"].get<double>(), Number(v["vehicle_targets"]), v["pd_dismount"].get<double>(),
                           Number(v["dismount_targets"]), v["false_alarms_per_frame"].get<double>(),
                           v["false_alarms_per_frame_per_km2"].get<double>(),
                           v.contains("false_alarms_on_standing")
                               ? fmt::format("; {} of the {} on parked or standing movers", Number(v["false_alarms_on_standing"]), Number(v["false_alarms"]))
                               : "",
                           v["precision"].get<double>(), v["recall"].get<double>()));
      // Pd against the true speed: where the misses of slow movers (stopping, pulling away) lie.
      if (v.contains("pd_by_speed") && !v["pd_by_speed"].empty()) {
        std::map<std::string, std::string> per_class;
        for (const auto& b : v["pd_by_speed"]) {
          std::string& line = per_class[b["class"].get<std::string>()];
          const std::string range = b.contains("max_speed_mps")
                                        ? fmt::format("{:g}-{:g} m/s", b["min_speed_mps"].get<double>(), b["max_speed_mps"].get<double>())
                                        : fmt::format("{:g}+ m/s", b["min_speed_mps"].get<double>());
          line += fmt::format("{}{} {:.2f} ({})", line.empty() ? "" : ", ", range, b["pd"].get<double>(), Number(b["targets"]));
        }
        std::string text;
        for (const char* cls : {"vehicle", "dismount"})
          if (per_class.count(cls)) text += fmt::format("{}{}s: {}", text.empty() ? "" : "; ", cls, per_class[cls]);
        h << Row("Pd by true speed (targets)", text);
      }
    }
    h << "</table>\n";
    // The first overlay and depth picture the stage wrote.
    std::error_code ec;
    std::vector<fs::path> overlays;
    for (const auto& e : fs::directory_iterator(out / "detect" / "overlays", ec))
      if (e.path().filename().string().rfind("frame_", 0) == 0) overlays.push_back(e.path());
    std::sort(overlays.begin(), overlays.end());
    if (!overlays.empty()) {
      const std::string id = overlays.front().stem().string().substr(6);
      recon_figure(overlays.front(), "detect_overlay", "Detections (red crosshairs) on frame " + id);
      recon_figure(out / "detect" / "overlays" / ("depth_" + id + ".png"), "detect_depth",
                   "Depth map of the model from frame " + id + "'s camera (red near, blue far)");
    }
  }

  // Pictures.
  std::vector<Figure> figures;
  auto add = [&](const fs::path& src, const std::string& name, const std::string& caption) {
    if (auto f = AddPicture(out, src, name, caption)) figures.push_back(*f);
  };
  if (!dataset.frames.empty()) {
    add(dataset.Resolve(dataset.frames.front().image), "frame_first", "First frame (" + dataset.frames.front().image + ")");
    const FrameRecord& mid = dataset.frames[dataset.frames.size() / 2];
    add(dataset.Resolve(mid.image), "frame_middle", "Frame half-way through the collection (" + mid.image + ")");
  }
  if (sim_dir) {
    add(*sim_dir / "quicklook" / "truth_dsm.png", "truth_dsm", "Truth DSM, height-coloured with hillshade (simulator truth)");
    add(*sim_dir / "quicklook" / "lidar_heights.png", "lidar", "Reference LIDAR of the LIDAR epoch (first returns), highest point per cell");
    add(*sim_dir / "quicklook" / "truth_ortho.png", "truth_ortho", "True orthophoto of the imagery epoch (simulator truth)");
    add(*sim_dir / "quicklook" / "reference_ortho.png", "reference_ortho", "Reference orthophoto: another time of day and season");
  }
  h << "<h2>Pictures</h2>\n<div class=\"gallery\">\n";
  for (const Figure& f : recon_figures) h << FigureHtml(f);
  for (const Figure& f : figures) h << FigureHtml(f);
  h << "</div>\n";

  // What is still to come, if anything.
  bool later = false;
  for (const StageRecord& s : report.stages) later |= s.status == "not built yet";
  if (later) {
    h << "<h2>Still to come</h2>\n<ul>\n";
    for (const StageRecord& s : report.stages)
      if (s.status == "not built yet") h << "<li><b>" << HtmlEscape(s.name) << "</b>: " << HtmlEscape(s.note) << "</li>\n";
    h << "</ul>\n";
  }
  h << "</body></html>\n";

  const fs::path path = out / "report.html";
  WriteFileAtomic(path, h.str());
  return path.string();
}

}  // namespace wami
