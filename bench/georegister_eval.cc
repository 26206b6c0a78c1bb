// Georegistration accuracy and speed against known transforms (docs/benchmarks.md, issue #7).
//
//   wami_eval_georegister MODEL REFERENCE [--truth-cameras T --cameras C] [--truth-surface DSM] [--split]
//                         [--synthetic SIDE] [--ortho] [--export DIR] [--compare-matrix FILE] [--joint] [name=value ...]
//
// MODEL: cloud or mesh (.ply/.las/.obj) or DSM (.tif); REFERENCE: LIDAR (.las/.ply) or DSM. Known
// similarities are planted on the model (up to 30 m, 2 deg, 0.5 % scale, tilts of a few hundredths of a
// degree) and the registration must undo them.
//   --truth-cameras T --cameras C: the simulator's truth.json and the calibrated cameras the model was
//       reconstructed with; the model's frame error is part of the truth: the alignment of the calibrated
//       cameras to the true ones that best explains their images (TrueFromCalibratedFrame; before
//       2026-12-25 the camera centres' similarity, still printed, which carries the GPS prior's errors).
//   --truth-surface DSM: the truth is instead the model's best fit to that dense true surface, which also
//       takes in the model's own low-order distortions (tilt, scale) that no registration can see past.
//   --split: MODEL is also the source of the reference (REFERENCE ignored): a random 20 % thinned to one
//       point per 2 m cell becomes the sparse reference, the other 80 % the dense model.
//   --synthetic SIDE: a synthetic town SIDE metres across (MODEL and REFERENCE ignored), for speed.
//   --ortho: MODEL and REFERENCE are orthos (3D-to-2D).
//   --export DIR: write the 24 m / 2 deg / 0.24 % planted model and the reference as PLY (for another
//       tool's ICP); --compare-matrix FILE: score that tool's 4x4 (applied to the planted model).
//   --joint: also run the baseline search without decoupling.
//   --model-ortho MO --reference-ortho RO: the model's true ortho and the reference ortho; each planted
//       similarity's horizontal part is planted on MO as well, both registrations run, and the frame
//       registration the cameras get (FrameRegistration: the 3D tilt and heights with the agreeing ortho's
//       horizontal, turn and scale) is scored against the same truth (columns f_*). An ortho without a
//       CRS (a world file alone) is taken to be in the reference's.
// EVAL_VERBOSE=1 in the environment prints each case's error components and stage times.
#include <fmt/format.h>

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <unordered_map>
#include <sstream>

#include "option_args.h"
#include "wami/core/error.h"
#include "wami/core/random.h"
#include "wami/core/statistics.h"
#include "wami/evaluate/camera_eval.h"
#include "wami/georegister/georegister.h"
#include "wami/georegister/test_town.h"
#include "wami/io/cameras_io.h"
#include "wami/io/las.h"
#include "wami/io/mesh_io.h"
#include "wami/io/ply.h"
#include "wami/io/raster_io.h"
#include "wami/sensor/geodesy.h"

using namespace wami;

namespace {

PointCloud ReadPoints(const std::string& path) {
  const std::string ext = std::filesystem::path(path).extension().string();
  if (ext == ".las") return ReadLas(path);
  if (ext == ".tif") return PointsFromRaster(ReadRaster(path));  // a DSM: one point per pixel centre
  if (ext == ".ply" && ReadPlyHeader(path).FaceCount() == 0) return ReadPlyPointCloud(path);
  const TriangleMesh mesh = ReadMesh(path);
  const double mpu = mesh.crs_wkt.empty() ? 1.0 : DescribeCrs(mesh.crs_wkt).metres_per_unit;
  return SampleSurface(mesh, 0.5 / mpu);
}

struct Plant {
  double dx, dy, dz, heading_deg, tilt_deg, scale;
};

Sim3d PlantAbout(const Plant& p, const Eigen::Vector3d& c, double mpu) {
  const Eigen::Quaterniond q = Eigen::Quaterniond(Eigen::AngleAxisd(p.heading_deg * M_PI / 180, Eigen::Vector3d::UnitZ())) *
                               Eigen::Quaterniond(Eigen::AngleAxisd(p.tilt_deg * M_PI / 180, Eigen::Vector3d(0.6, 0.8, 0)));
  return Sim3d(1, Eigen::Quaterniond::Identity(), c + Eigen::Vector3d(p.dx, p.dy, p.dz) / mpu) * Sim3d(p.scale, q, Eigen::Vector3d::Zero()) *
         Sim3d(1, Eigen::Quaterniond::Identity(), -c);
}

// A planted similarity on an ortho with holes (NaN): bicubic on the holes filled from their surroundings,
// then the holes put back where the nearest source pixel is one. Bilinear sampling with NaN would grow
// every hole by a pixel, which moves the registered scale by ~5e-5 (docs/benchmarks.md), an artefact of
// the planting the pipeline's own orthos never see. EVAL_BILINEAR=1: that bilinear warp, for comparison.
cv::Mat PlantOnOrtho(const cv::Mat& src, const cv::Mat& m) {
  const cv::Scalar nan(std::numeric_limits<float>::quiet_NaN());
  cv::Mat dst;
  if (getenv("EVAL_BILINEAR")) {
    cv::warpAffine(src, dst, m, src.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, nan);
    return dst;
  }
  const cv::Mat valid = src == src;  // 255 where finite
  cv::Mat weight, filled = src.clone(), num, den, around;
  valid.convertTo(weight, CV_32F, 1.0 / 255);
  filled.setTo(0, ~valid);
  cv::GaussianBlur(filled, num, cv::Size(0, 0), 3);
  cv::GaussianBlur(weight, den, cv::Size(0, 0), 3);
  cv::divide(num, den, around);
  around.setTo(cv::mean(src, valid), den <= 1e-3);
  around.copyTo(filled, ~valid);
  cv::Mat valid_dst;
  cv::warpAffine(filled, dst, m, src.size(), cv::INTER_CUBIC, cv::BORDER_CONSTANT, nan);
  cv::warpAffine(valid, valid_dst, m, src.size(), cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
  dst.setTo(nan, valid_dst == 0);
  return dst;
}

// 3D-to-2D: MODEL and REFERENCE are orthos; the model ortho is warped by planted similarities (about its
// centre) and the registration must return their inverse.
int EvaluateOrtho(const std::string& model_path, const std::string& reference_path) {
  const Raster model = ReadRaster(model_path), reference = ReadRaster(reference_path);
  const auto& gt = model.geo_transform->gt;
  const double g = gt[1];
  const Eigen::Vector2d pivot(gt[0] + 0.5 * model.width() * g, gt[3] - 0.5 * model.height() * g);
  struct P2 {
    double tx, ty, deg, scale;
  };
  const std::vector<P2> plants = {{0, 0, 0, 1}, {12.3, -7.7, 0, 1}, {-25.1, 18.4, 1.5, 1.004}, {20, 20, -2, 0.996}, {-8, -29, 0.7, 1.005}};
  fmt::print("{:>7} {:>6} {:>6} | {:>8} {:>9} {:>9} {:>8} | {:>6}\n", "plant_m", "deg", "scale", "err_m", "err_px", "rot_deg", "scale_e", "s");
  std::vector<double> errs;
  for (const P2& p : plants) {
    Raster planted = model;
    cv::Mat src;
    model.bands[0].convertTo(src, CV_32F);
    // W in pixel coordinates (columns east, rows south): map CCW is screen CCW with north up.
    cv::Mat M = cv::getRotationMatrix2D(cv::Point2f(model.width() / 2.0f, model.height() / 2.0f), p.deg, p.scale);
    M.at<double>(0, 2) += p.tx / g;
    M.at<double>(1, 2) -= p.ty / g;
    planted.bands = {PlantOnOrtho(src, M)};
    OrthoRegisterOptions o;
    const OrthoRegisterReport rep = RegisterOrtho(o, planted, reference);
    // Expected: W^-1 (the unplanted model is taken as registered).
    const double th = p.deg * M_PI / 180;
    const Eigen::Rotation2Dd R(th);
    Similarity2d expected;
    expected.angle = -th;
    expected.scale = 1 / p.scale;
    expected.translation = -(R.inverse() * Eigen::Vector2d(p.tx, p.ty)) / p.scale;
    // Error: RMS displacement over the model's extent.
    double e2 = 0;
    int n = 0;
    for (double fy = -0.4; fy <= 0.41; fy += 0.2)
      for (double fx = -0.4; fx <= 0.41; fx += 0.2) {
        const Eigen::Vector2d q = pivot + Eigen::Vector2d(fx * model.width() * g, fy * model.height() * g);
        const Eigen::Vector2d a = rep.transform.Apply(q - rep.pivot_crs, Eigen::Vector2d::Zero()) + rep.pivot_crs;
        const Eigen::Vector2d b = expected.Apply(q - pivot, Eigen::Vector2d::Zero()) + pivot;
        e2 += (a - b).squaredNorm();
        ++n;
      }
    const double err = std::sqrt(e2 / n);
    errs.push_back(err);
    fmt::print("{:>7.1f} {:>6.2f} {:>6.3f} | {:>8.3f} {:>9.3f} {:>9.4f} {:>8.1e} | {:>6.2f} {}\n", std::hypot(p.tx, p.ty), p.deg, p.scale, err,
               err / rep.reference_pixel_m, std::abs(rep.transform.angle - expected.angle) * 180 / M_PI,
               std::abs(rep.transform.scale / expected.scale - 1), rep.seconds, rep.low_confidence ? "LOW" : "");
  }
  fmt::print("median error {:.3f} m, max {:.3f} m\n", Median(errs), *std::max_element(errs.begin(), errs.end()));
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    if (argc < 3) {
      std::cerr << "usage: wami_eval_georegister MODEL REFERENCE [--truth-cameras T --cameras C] [--split] [--joint] [name=value ...]\n";
      return 2;
    }
    GeoregisterOptions options;
    std::string truth_cams, cams, truth_surface, export_dir, compare_matrix, model_ortho_path, reference_ortho_path;
    bool split = false, joint = false, ortho = false;
    double synthetic = 0;
    for (int i = 3; i < argc; ++i) {
      const std::string a = argv[i];
      if (a == "--truth-cameras" && i + 1 < argc) truth_cams = argv[++i];
      else if (a == "--cameras" && i + 1 < argc) cams = argv[++i];
      else if (a == "--truth-surface" && i + 1 < argc) truth_surface = argv[++i];
      else if (a == "--split") split = true;
      else if (a == "--ortho") ortho = true;
      else if (a == "--export" && i + 1 < argc) export_dir = argv[++i];
      else if (a == "--compare-matrix" && i + 1 < argc) compare_matrix = argv[++i];
      else if (a == "--synthetic" && i + 1 < argc) synthetic = std::stod(argv[++i]);
      else if (a == "--joint") joint = true;
      else if (a == "--model-ortho" && i + 1 < argc) model_ortho_path = argv[++i];
      else if (a == "--reference-ortho" && i + 1 < argc) reference_ortho_path = argv[++i];
      else if (!bench::SetOptionArg(options, a)) throw InvalidOption("unknown argument " + a);
    }
    if (ortho) return EvaluateOrtho(argv[1], argv[2]);
    PointCloud model, reference;
    if (synthetic > 0) {
      // A synthetic town SIDE metres across (MODEL and REFERENCE ignored): a 0.5 m model with walls, 2 m LIDAR.
      const double half = synthetic / 2;
      const Town town = MakeTown(half, int(synthetic * synthetic / 2000), 5);
      const Eigen::Vector3d centre(500000, 4400000, 0);
      model = SampleTown(town, half * 0.95, 0.5, 0.15, true, 1, centre);
      reference = SampleTown(town, half, 2.0, 0.1, false, 2, centre);
      model.crs_wkt = reference.crs_wkt = "EPSG:32617";
    } else {
      model = ReadPoints(argv[1]);
    }
    if (synthetic > 0) {
    } else if (split) {
      // 20 % of the points, one per 2 m cell, make the sparse reference; the rest the dense model.
      const double mpu = model.crs_wkt.empty() ? 1.0 : DescribeCrs(model.crs_wkt).metres_per_unit;
      const double cell = 2.0 / mpu;
      std::unordered_map<std::int64_t, char> used;
      PointCloud dense;
      dense.crs_wkt = reference.crs_wkt = model.crs_wkt;
      for (std::size_t i = 0; i < model.size(); ++i) {
        const Eigen::Vector3d& p = model.xyz[i];
        if (UnitFromBits(Hash(i, 77)) < 0.2) {
          const std::int64_t key = (std::int64_t(std::floor(p.x() / cell)) << 32) ^ std::int64_t(std::floor(p.y() / cell));
          if (!used[key]) {
            used[key] = 1;
            reference.xyz.push_back(p);
          }
        } else {
          dense.xyz.push_back(p);
        }
      }
      model = std::move(dense);
    } else {
      reference = ReadPoints(argv[2]);
    }
    const double mpu = reference.crs_wkt.empty() ? 1.0 : DescribeCrs(reference.crs_wkt).metres_per_unit;
    // The model frame's own error against the truth (identity unless cameras say otherwise).
    Sim3d true_from_model;
    if (!truth_cams.empty()) {
      const CameraSet truth = ReadCameraSet(truth_cams), est = ReadCameraSet(cams);
      std::vector<Eigen::Vector3d> a, b;
      for (const auto& [frame, pose] : est.cam_from_world) {
        const auto it = truth.cam_from_world.find(frame);
        if (it == truth.cam_from_world.end()) continue;
        a.push_back(pose.Inverse().translation + est.origin);
        b.push_back(it->second.Inverse().translation + truth.origin);
      }
      Eigen::Matrix3Xd A(3, a.size()), B(3, b.size());
      const Eigen::Vector3d c = a[0];
      for (std::size_t i = 0; i < a.size(); ++i) A.col(i) = a[i] - c, B.col(i) = b[i] - c;
      const Sim3d local = Sim3d::Align(A, B);
      true_from_model = Sim3d(1, Eigen::Quaterniond::Identity(), c) * local * Sim3d(1, Eigen::Quaterniond::Identity(), -c);
      double rms = 0;
      for (std::size_t i = 0; i < a.size(); ++i) rms += (true_from_model * a[i] - b[i]).squaredNorm();
      fmt::print("model frame vs truth (camera centres, {} frames, residual RMS {:.3f} m): shift at the model centre ", a.size(),
                 std::sqrt(rms / a.size()));
      const Eigen::Vector3d mc = model.Bounds().center();
      const Eigen::Vector3d sh = (true_from_model * mc - mc) * mpu;
      fmt::print("({:.2f}, {:.2f}, {:.2f}) m, rotation {:.4f} deg, scale {:.6f}\n", sh.x(), sh.y(), sh.z(),
                 RotationAngle(true_from_model.rotation, Eigen::Quaterniond::Identity()) * 180 / M_PI, true_from_model.scale);
      true_from_model = TrueFromCalibratedFrame(cams, truth_cams);
      const Eigen::Vector3d si = (true_from_model * mc - mc) * mpu;
      fmt::print("model frame vs truth (the images, the truth used): shift at the model centre ({:.2f}, {:.2f}, {:.2f}) m, rotation {:.4f} deg, scale {:.6f}\n",
                 si.x(), si.y(), si.z(), RotationAngle(true_from_model.rotation, Eigen::Quaterniond::Identity()) * 180 / M_PI,
                 true_from_model.scale);
    }
    if (!truth_surface.empty()) {
      // The truth is the similarity that best fits the model to the true surface (a dense, noiseless,
      // complete DSM): a model with its own distortions cannot be registered better than that.
      GeoregisterOptions o = options;
      o.bootstrap = 0;
      const GeoregisterResult fit = Georegister(o, model, ReadPoints(truth_surface));
      const Eigen::Vector3d mc = model.Bounds().center();
      const Eigen::Vector3d sh = (fit.report.ref_from_model * mc - mc) * mpu;
      fmt::print("best fit of the model to the true surface: shift at the model centre ({:.3f}, {:.3f}, {:.3f}) m, rotation {:.4f} deg, scale {:.6f}\n",
                 sh.x(), sh.y(), sh.z(), RotationAngle(fit.report.ref_from_model.rotation, Eigen::Quaterniond::Identity()) * 180 / M_PI,
                 fit.report.ref_from_model.scale);
      if (!truth_cams.empty()) {
        std::vector<Eigen::Vector3d> check;
        for (std::size_t i = 0; i < model.size(); i += std::max<std::size_t>(1, model.size() / 5000)) check.push_back(model.xyz[i]);
        const TransformDifference d = CompareTransforms(fit.report.ref_from_model, true_from_model, check);
        fmt::print("  vs the images' frame: {:.3f} m horizontal, {:.3f} m vertical RMS, {:.4f} deg, scale {:.1e}\n",
                   d.horizontal_rms_m * mpu, d.vertical_rms_m * mpu, d.rotation_deg, d.scale_error);
      }
      true_from_model = fit.report.ref_from_model;
    }
    fmt::print("model {} points, reference {} points, metres per unit {}\n", model.size(), reference.size(), mpu);
    const std::vector<Plant> plants = {{17, -17, 2, 2.0, 0, 1.0024}, {0, 0, 0, 0, 0, 1},         {30, 0, 5, 0, 0.02, 1.0},     {21, -21, -8, 2.0, 0.02, 1.005},
                                       {-25, 15, 3, -1.5, 0.03, 0.995}, {10, 28, 0, 1.0, -0.02, 1.003}, {-18, -24, 12, -2.0, 0.01, 0.996}};
    const Eigen::Vector3d centre = model.Bounds().center();
    // The baseline case: 24 m, 2 deg, 0.24 % scale (CloudCompare's ICP is run on the exported pair).
    const Plant baseline_case{17, -17, 2, 2.0, 0, 1.0024};
    if (!export_dir.empty() || !compare_matrix.empty()) {
      PointCloud moved = model;
      const Sim3d planted = PlantAbout(baseline_case, centre, mpu);
      ApplySimilarity(planted, &moved);
      if (!export_dir.empty()) {
        std::filesystem::create_directories(export_dir);
        WritePlyPointCloud(std::filesystem::path(export_dir) / "model_planted.ply", moved);
        WritePlyPointCloud(std::filesystem::path(export_dir) / "reference.ply", reference);
        fmt::print("wrote {}/model_planted.ply ({} points) and reference.ply ({} points)\n", export_dir, moved.size(), reference.size());
        return 0;
      }
      // A 4x4 (e.g. CloudCompare's registration matrix, applied to model_planted) against the truth.
      std::ifstream in(compare_matrix);
      Eigen::Matrix4d m;
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c)
          if (!(in >> m(r, c))) throw FileError(compare_matrix, "expected 16 numbers");
      Eigen::Matrix3d R = m.topLeftCorner<3, 3>();
      const double scale = std::cbrt(R.determinant());
      const Eigen::JacobiSVD<Eigen::Matrix3d> svd(R / scale, Eigen::ComputeFullU | Eigen::ComputeFullV);
      const Sim3d estimate(scale, Eigen::Quaterniond(svd.matrixU() * svd.matrixV().transpose()), m.topRightCorner<3, 1>());
      std::vector<Eigen::Vector3d> check;
      for (std::size_t i = 0; i < moved.size(); i += std::max<std::size_t>(1, moved.size() / 5000)) check.push_back(moved.xyz[i]);
      const Sim3d truth = true_from_model * planted.Inverse();
      std::vector<double> h;
      for (const auto& p : check) h.push_back((estimate * p - truth * p).head<2>().norm() * mpu);
      const TransformDifference d = CompareTransforms(estimate, truth, check);
      fmt::print("matrix {}: horizontal median {:.3f} m, max {:.3f} m, RMS {:.3f} m; vertical RMS {:.3f} m; rotation {:.4f} deg; scale {:.1e}\n",
                 compare_matrix, Median(h), *std::max_element(h.begin(), h.end()), d.horizontal_rms_m * mpu, d.vertical_rms_m * mpu,
                 d.rotation_deg, d.scale_error);
      return 0;
    }
    std::optional<Raster> model_ortho, reference_ortho;
    if (!model_ortho_path.empty() && !reference_ortho_path.empty()) {
      model_ortho = ReadRaster(model_ortho_path), reference_ortho = ReadRaster(reference_ortho_path);
      // An ortho with a world file alone (no CRS) is taken to be in the LIDAR's CRS, as wami run takes it.
      for (Raster* r : {&*model_ortho, &*reference_ortho})
        if (r->crs_wkt.empty()) r->crs_wkt = reference.crs_wkt;
    }
    std::vector<std::string> searches{"decoupled"};
    if (joint) searches.push_back("joint");
    for (const std::string& search : searches) {
      std::vector<double> h, v, r, s, t, tsearch, fh, fv, fr, fs;
      fmt::print("\n{:<9} {:>6} {:>5} {:>6} | {:>7} {:>7} {:>8} {:>8} | {:>7} {:>7} | {:>6} {:>6} {}{}\n", search, "plant_m", "deg", "scale",
                 "h_rms_m", "v_rms_m", "rot_deg", "scale_e", "unc_h", "unc_v", "search", "total", "flags",
                 model_ortho ? " | f_h_m   f_v_m   f_rot    f_scale  from" : "");
      for (const Plant& p : plants) {
        PointCloud moved = model;
        const Sim3d planted = PlantAbout(p, centre, mpu);
        ApplySimilarity(planted, &moved);
        GeoregisterOptions o = options;
        o.search = search;
        const GeoregisterResult res = Georegister(o, moved, reference);
        const Sim3d truth = true_from_model * planted.Inverse();
        std::vector<Eigen::Vector3d> check;
        for (std::size_t i = 0; i < moved.size(); i += std::max<std::size_t>(1, moved.size() / 5000)) check.push_back(moved.xyz[i]);
        const TransformDifference d = CompareTransforms(res.report.ref_from_model, truth, check);
        std::vector<double> hd;
        for (const auto& q : check) hd.push_back((res.report.ref_from_model * q - truth * q).head<2>().norm() * mpu);
        if (&p == &plants.front())
          fmt::print("  (24 m / 2 deg / 0.24 % case: horizontal median {:.3f} m, max {:.3f} m)\n", Median(hd),
                     *std::max_element(hd.begin(), hd.end()));
        const auto& rp = res.report;
        if (getenv("EVAL_VERBOSE")) {
          const Eigen::AngleAxisd e(res.report.ref_from_model.rotation * truth.rotation.conjugate());
          const Eigen::Vector3d c = moved.Bounds().center();
          std::ostringstream os;
          os << "  error: rotation " << (e.axis() * e.angle() * 180 / M_PI).transpose() << " deg, scale "
             << res.report.ref_from_model.scale / truth.scale - 1 << ", shift at centre " << (res.report.ref_from_model * c - truth * c).transpose() * mpu
             << " m; refine " << res.report.refine_iterations << " iterations, sigma " << res.report.refine_sigma_m << " m, inliers "
             << res.report.refine_inlier_fraction << "; MI stage " << res.report.horizontal.translation.transpose() << " "
             << res.report.horizontal.angle * 180 / M_PI << " deg " << res.report.horizontal.scale << "\n  seconds "
             << res.report.ToJson()["seconds"].dump() << "\n";
          std::cout << os.str() << std::flush;
        }
        std::string frame_columns;
        if (model_ortho) {
          // The planted similarity's horizontal part on the model's ortho (pixel centres at integer coordinates).
          const auto& gt = model_ortho->geo_transform->gt;
          const Eigen::Matrix2d to_crs = Eigen::Vector2d(gt[1], gt[5]).asDiagonal();
          const Eigen::Vector2d corner(gt[0] + 0.5 * gt[1], gt[3] + 0.5 * gt[5]);
          // At the model's mean height: a planted tilt moves the surface sideways by its height above the CRS's zero.
          const Eigen::Matrix3d sr = planted.scale * planted.rotation.toRotationMatrix();
          const Eigen::Matrix2d lin = sr.topLeftCorner<2, 2>();
          const Eigen::Vector2d off = planted.translation.head<2>() + sr.topRightCorner<2, 1>() * centre.z();
          const Eigen::Matrix2d a = to_crs.inverse() * lin * to_crs;
          const Eigen::Vector2d b = to_crs.inverse() * (lin * corner + off - corner);
          const cv::Mat m = (cv::Mat_<double>(2, 3) << a(0, 0), a(0, 1), b.x(), a(1, 0), a(1, 1), b.y());
          cv::Mat src;
          model_ortho->bands[0].convertTo(src, CV_32F);
          Raster planted_ortho = *model_ortho;
          planted_ortho.bands = {PlantOnOrtho(src, m)};
          const OrthoRegisterReport o = RegisterOrtho(OrthoRegisterOptions(), planted_ortho, *reference_ortho);
          const bool agrees = OrthoAgreesWith3d(rp.ref_from_model, o);
          if (getenv("EVAL_VERBOSE"))
            fmt::print("  ortho: shift ({:.3f}, {:.3f}) m, {:.5f} deg, scale {:.7f}; {:.2f} m from the 3D one's shift\n", o.transform.translation.x(),
                       o.transform.translation.y(), o.transform.angle * 180 / M_PI, o.transform.scale, OrthoDifferenceFrom3d(rp.ref_from_model, o));
          const Sim3d frame = agrees ? FrameRegistration(rp.ref_from_model, rp.pivot_crs.z(), o) : rp.ref_from_model;
          const TransformDifference f = CompareTransforms(frame, truth, check);
          frame_columns = fmt::format(" | {:>6.3f} {:>7.3f} {:>8.4f} {:>8.1e} {}", f.horizontal_rms_m * mpu, f.vertical_rms_m * mpu, f.rotation_deg,
                                      f.scale_error, agrees ? "3d+2d" : "3d");
          fh.push_back(f.horizontal_rms_m * mpu), fv.push_back(f.vertical_rms_m * mpu), fr.push_back(f.rotation_deg), fs.push_back(f.scale_error);
        }
        fmt::print("{:<9} {:>6.1f} {:>5.2f} {:>6.3f} | {:>7.3f} {:>7.3f} {:>8.4f} {:>8.1e} | {:>7.3f} {:>7.3f} | {:>6.2f} {:>6.2f} {}{}\n", "",
                   std::hypot(p.dx, p.dy), p.heading_deg, p.scale, d.horizontal_rms_m * mpu, d.vertical_rms_m * mpu, d.rotation_deg,
                   d.scale_error, rp.uncertainty.horizontal_rms_m, rp.uncertainty.vertical_rms_m, rp.search_seconds, rp.total_seconds,
                   rp.low_confidence ? "LOW" : "", frame_columns);
        h.push_back(d.horizontal_rms_m * mpu), v.push_back(d.vertical_rms_m * mpu), r.push_back(d.rotation_deg), s.push_back(d.scale_error);
        t.push_back(rp.total_seconds), tsearch.push_back(rp.search_seconds);
      }
      fmt::print("{:<9} medians: h {:.3f} m (max {:.3f}), v {:.3f} m (max {:.3f}), rot {:.4f} deg (max {:.4f}), scale {:.1e} (max {:.1e}), "
                 "search {:.3f} s, total {:.2f} s\n",
                 search, Median(h), *std::max_element(h.begin(), h.end()), Median(v), *std::max_element(v.begin(), v.end()), Median(r),
                 *std::max_element(r.begin(), r.end()), Median(s), *std::max_element(s.begin(), s.end()), Median(tsearch), Median(t));
      if (!fh.empty())
        fmt::print("frame registration medians: h {:.3f} m (max {:.3f}), v {:.3f} m (max {:.3f}), rot {:.4f} deg (max {:.4f}), scale {:.1e} (max {:.1e})\n",
                   Median(fh), *std::max_element(fh.begin(), fh.end()), Median(fv), *std::max_element(fv.begin(), fv.end()), Median(fr),
                   *std::max_element(fr.begin(), fr.end()), Median(fs), *std::max_element(fs.begin(), fs.end()));
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "wami_eval_georegister: " << e.what() << "\n";
    return 1;
  }
}
