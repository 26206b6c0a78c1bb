#include "wami/evaluate/georegister_eval.h"

#include <algorithm>
#include <cmath>

#include "wami/io/mesh_io.h"
#include "wami/io/raster_io.h"
#include "wami/sensor/geodesy.h"

namespace wami {

nlohmann::ordered_json EvaluateGeoregistration(const GeoregisterOptions& options, const std::filesystem::path& model_mesh,
                                               const Sim3d& estimate, const std::filesystem::path& truth_dsm,
                                               const std::optional<OrthoShift>& ortho, int threads, const std::optional<Sim3d>& true_from_frame,
                                               const std::optional<Sim3d>& frame_registration) {
  GeoregisterOptions o = options;
  o.bootstrap = 0;
  const TriangleMesh mesh = ReadMesh(model_mesh);
  const double mpu = mesh.crs_wkt.empty() ? 1.0 : DescribeCrs(mesh.crs_wkt).metres_per_unit;
  const PointCloud model = SampleSurface(mesh, o.grid_spacing_m / 2 / mpu);
  const GeoregisterResult fit = Georegister(o, model, PointsFromRaster(ReadRaster(truth_dsm)), threads);
  std::vector<Eigen::Vector3d> check;
  for (std::size_t i = 0; i < model.size(); i += std::max<std::size_t>(1, model.size() / 5000)) check.push_back(model.xyz[i]);
  const TransformDifference d = CompareTransforms(estimate, fit.report.ref_from_model, check);
  const Eigen::Vector3d c = fit.report.pivot_crs;
  const Eigen::Vector3d datum = (fit.report.ref_from_model * c - c) * mpu;
  nlohmann::ordered_json j = {
      {"truth", "the model's best fit to the true DSM"},
      {"model_frame_offset_m", {datum.x(), datum.y(), datum.z()}},
      {"model_frame_rotation_deg", RotationAngle(fit.report.ref_from_model.rotation, Eigen::Quaterniond::Identity()) * 180 / M_PI},
      {"model_frame_scale", fit.report.ref_from_model.scale},
      {"horizontal_rms_m", d.horizontal_rms_m * mpu},
      {"vertical_rms_m", d.vertical_rms_m * mpu},
      {"rotation_deg", d.rotation_deg},
      {"scale_error", d.scale_error}};
  // The ortho's shift at its pivot, at the model's mean height, against a truth's.
  auto ortho_error = [&](const Sim3d& truth) {
    const Eigen::Vector3d p(ortho->pivot.x(), ortho->pivot.y(), c.z());
    return (ortho->translation_m - ((truth * p - p) * mpu).head<2>()).norm();
  };
  if (ortho) j["ortho_shift_error_m"] = ortho_error(fit.report.ref_from_model);
  if (true_from_frame) {
    const TransformDifference f = CompareTransforms(estimate, *true_from_frame, check);
    const Eigen::Vector3d frame_datum = (*true_from_frame * c - c) * mpu;
    nlohmann::ordered_json v = {
        {"truth", "the calibrated cameras' alignment to the true ones that best explains the images"},
        {"frame_offset_m", {frame_datum.x(), frame_datum.y(), frame_datum.z()}},
        {"frame_rotation_deg", RotationAngle(true_from_frame->rotation, Eigen::Quaterniond::Identity()) * 180 / M_PI},
        {"frame_scale", true_from_frame->scale},
        {"horizontal_rms_m", f.horizontal_rms_m * mpu},
        {"vertical_rms_m", f.vertical_rms_m * mpu},
        {"rotation_deg", f.rotation_deg},
        {"scale_error", f.scale_error}};
    if (ortho) v["ortho_shift_error_m"] = ortho_error(*true_from_frame);
    // How far the model's shape sits from where its cameras put it: the two truths compared.
    v["model_vs_frame_horizontal_rms_m"] = CompareTransforms(fit.report.ref_from_model, *true_from_frame, check).horizontal_rms_m * mpu;
    if (frame_registration) {
      const TransformDifference r = CompareTransforms(*frame_registration, *true_from_frame, check);
      v["frame_registration"] = {{"horizontal_rms_m", r.horizontal_rms_m * mpu},
                                 {"vertical_rms_m", r.vertical_rms_m * mpu},
                                 {"rotation_deg", r.rotation_deg},
                                 {"scale_error", r.scale_error}};
    }
    j["vs_calibrated_frame"] = v;
  }
  return j;
}

}  // namespace wami
