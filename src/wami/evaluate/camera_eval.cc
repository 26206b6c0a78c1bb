#include "wami/evaluate/camera_eval.h"

#include <fmt/format.h>

#include <cmath>

#include "wami/core/error.h"

namespace wami {

CameraAccuracy EvaluateCameras(const CameraSet& est, const CameraSet& truth, const std::vector<Eigen::Vector3d>& points,
                               const std::optional<Eigen::Matrix3d>& est_mount, const std::optional<Eigen::Matrix3d>& true_mount) {
  CameraAccuracy a;
  struct Pair {
    Rigid3d est_cw, true_cw;  // cam_from_world in CRS units (origin folded in)
  };
  std::vector<Pair> pairs;
  for (const auto& [frame, pose] : est.cam_from_world) {
    const auto it = truth.cam_from_world.find(frame);
    if (it == truth.cam_from_world.end()) continue;
    pairs.push_back({est.InWorldAt(pose, Eigen::Vector3d::Zero()), truth.InWorldAt(it->second, Eigen::Vector3d::Zero())});
  }
  if (pairs.size() < 3) throw Error(fmt::format("evaluate: only {} frames have both an estimated and a true camera (need 3)", pairs.size()));
  a.frames = pairs.size();
  // Centres and the best similarity (about the first centre, for conditioning).
  const Eigen::Vector3d c0 = pairs[0].true_cw.Inverse().translation;
  Eigen::Matrix3Xd A(3, pairs.size()), B(3, pairs.size());
  std::vector<double> raw, att;
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const Eigen::Vector3d ce = pairs[i].est_cw.Inverse().translation, ct = pairs[i].true_cw.Inverse().translation;
    A.col(i) = ce - c0;
    B.col(i) = ct - c0;
    raw.push_back((ce - ct).norm());
    att.push_back(RotationAngle(pairs[i].est_cw.rotation, pairs[i].true_cw.rotation) * 180 / M_PI);
  }
  const Sim3d local = Sim3d::Align(A, B);
  a.true_from_estimated = Sim3d(1, Eigen::Quaterniond::Identity(), c0) * local * Sim3d(1, Eigen::Quaterniond::Identity(), -c0);
  std::vector<double> aligned;
  for (std::size_t i = 0; i < pairs.size(); ++i) aligned.push_back((local * Eigen::Vector3d(A.col(i)) - Eigen::Vector3d(B.col(i))).norm());
  a.centre_error_m = SummariseDistances(raw);
  a.centre_error_aligned_m = SummariseDistances(aligned);
  a.attitude_error_deg = SummariseDistances(att);
  // Relative registration: a truth point X seen by the true camera at u; the estimated camera sees the
  // same point where the estimated frame has it, S^-1 X.
  const Sim3d est_from_true = a.true_from_estimated.Inverse();
  std::vector<double> px;
  for (const Pair& p : pairs)
    for (const Eigen::Vector3d& X : points) {
      const auto ut = truth.intrinsics.Project(p.true_cw * X);
      if (!ut || !truth.intrinsics.InImage(*ut)) continue;
      const auto ue = est.intrinsics.Project(p.est_cw * (est_from_true * X));
      if (!ue) continue;
      px.push_back((*ue - *ut).norm());
    }
  a.relative_registration_px = SummariseDistances(px);
  a.focal_error_fraction = est.intrinsics.fx() / truth.intrinsics.fx() - 1;
  a.principal_point_error_px = {est.intrinsics.cx() - truth.intrinsics.cx(), est.intrinsics.cy() - truth.intrinsics.cy()};
  a.k1_error = est.intrinsics.params[camera_param::kK1] - truth.intrinsics.params[camera_param::kK1];
  a.k2_error = est.intrinsics.params[camera_param::kK2] - truth.intrinsics.params[camera_param::kK2];
  if (est_mount && true_mount) a.boresight_error_deg = Eigen::AngleAxisd(est_mount->transpose() * *true_mount).angle() * 180 / M_PI;
  return a;
}

nlohmann::ordered_json CameraAccuracy::ToJson() const {
  nlohmann::ordered_json j;
  j["frames"] = frames;
  j["centre_error_m"] = centre_error_m.ToJson();
  j["centre_error_after_similarity_m"] = centre_error_aligned_m.ToJson();
  j["estimated_frame_vs_true"] = {{"rotation_deg", RotationAngle(true_from_estimated.rotation, Eigen::Quaterniond::Identity()) * 180 / M_PI},
                                  {"scale", true_from_estimated.scale}};
  j["attitude_error_deg"] = attitude_error_deg.ToJson();
  j["relative_registration_px"] = relative_registration_px.ToJson();
  j["relative_registration_px"]["note"] = "truth points through the estimated vs the true cameras after the best 7-DOF alignment";
  j["focal_error_percent"] = 100 * focal_error_fraction;
  j["principal_point_error_px"] = {principal_point_error_px.x(), principal_point_error_px.y()};
  j["k1_error"] = k1_error;
  j["k2_error"] = k2_error;
  if (boresight_error_deg) j["boresight_error_deg"] = *boresight_error_deg;
  return j;
}

}  // namespace wami
