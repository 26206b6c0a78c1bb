#include "wami/evaluate/camera_eval.h"

#include "wami/geometry/point_sets.h"

#include <fmt/format.h>

#include <cmath>

#include <Eigen/Dense>

#include "wami/core/error.h"
#include "wami/core/statistics.h"
#include "wami/io/ply.h"
#include "wami/sensor/geodesy.h"

namespace wami {

namespace {

// Unit camera-frame rays of a 9 x 7 grid of pixels over the image.
std::vector<Eigen::Vector3d> GridRays(const Camera& camera) {
  std::vector<Eigen::Vector3d> rays;
  for (int j = 0; j < 7; ++j)
    for (int i = 0; i < 9; ++i)
      rays.push_back(camera.Unproject(Eigen::Vector2d((i + 0.5) * camera.width / 9.0 - 0.5, (j + 0.5) * camera.height / 7.0 - 0.5)).normalized());
  return rays;
}

// RMS angle (degrees) between corresponding unit rays.
double RmsAngleDeg(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b) {
  double s = 0;
  for (std::size_t k = 0; k < a.size(); ++k) s += std::pow(std::atan2(a[k].cross(b[k]).norm(), a[k].dot(b[k])), 2);
  return std::sqrt(s / double(a.size())) * 180 / M_PI;
}

// The rotation nearest to m in the Frobenius norm.
Eigen::Matrix3d NearestRotation(const Eigen::Matrix3d& m) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1 : 1;
  return svd.matrixU() * d * svd.matrixV().transpose();
}

// The rotation R minimising sum |R a_k - b_k|^2 over unit rays from one origin (no centroid: the
// bundle's mean direction is what a mount error turns).
Eigen::Matrix3d BestRotation(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b) {
  Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
  for (std::size_t k = 0; k < a.size(); ++k) h += b[k] * a[k].transpose();
  return NearestRotation(h);
}

double AngleDeg(const Eigen::Matrix3d& r) { return Eigen::AngleAxisd(r).angle() * 180 / M_PI; }

// Mean of rotations near each other (the chordal L2 mean: their sum projected onto the rotations).
Eigen::Matrix3d MeanRotation(const std::vector<Eigen::Matrix3d>& rs) {
  Eigen::Matrix3d sum = Eigen::Matrix3d::Zero();
  for (const Eigen::Matrix3d& r : rs) sum += r;
  return NearestRotation(sum);
}

}  // namespace

CameraAccuracy EvaluateCameras(const CameraSet& est, const CameraSet& truth, const std::vector<Eigen::Vector3d>& points,
                               const std::optional<Eigen::Matrix3d>& est_mount, const std::optional<Eigen::Matrix3d>& true_mount,
                               const std::map<std::int64_t, Eigen::Matrix3d>& world_from_body_ins) {
  CameraAccuracy a;
  struct Pair {
    Rigid3d est_cw, true_cw;  // cam_from_world in CRS units (origin folded in)
    std::int64_t frame = 0;
  };
  std::vector<Pair> pairs;
  for (const auto& [frame, pose] : est.cam_from_world) {
    const auto it = truth.cam_from_world.find(frame);
    if (it == truth.cam_from_world.end()) continue;
    pairs.push_back({est.InWorldAt(pose, Eigen::Vector3d::Zero()), truth.InWorldAt(it->second, Eigen::Vector3d::Zero()), frame});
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
  // same point where the estimated frame has it, S^-1 X. S is the similarity that best explains the
  // images (least squares over these reprojections), started from the centres' similarity: centre
  // errors that the attitudes compensate (the GPS prior pulls centres, the images the pointing) are not
  // registration errors. The centres' similarity alone is reported too.
  struct Seen {
    std::size_t pair;
    Eigen::Vector3d X;
    Eigen::Vector2d u;
  };
  std::vector<Seen> seen;
  for (std::size_t i = 0; i < pairs.size(); ++i)
    for (const Eigen::Vector3d& X : points) {
      const auto ut = truth.intrinsics.Project(pairs[i].true_cw * X);
      if (ut && truth.intrinsics.InImage(*ut)) seen.push_back({i, X, *ut});
    }
  const Sim3d centres_est_from_true = a.true_from_estimated.Inverse();
  auto registration = [&](const Sim3d& est_from_true, std::vector<std::pair<std::int64_t, double>>* per_frame) {
    std::vector<double> px;
    std::vector<std::vector<double>> by_pair(pairs.size());
    for (const Seen& v : seen) {
      const auto ue = est.intrinsics.Project(pairs[v.pair].est_cw * (est_from_true * v.X));
      if (!ue) continue;
      px.push_back((*ue - v.u).norm());
      by_pair[v.pair].push_back(px.back());
    }
    if (per_frame)
      for (std::size_t i = 0; i < pairs.size(); ++i)
        if (!by_pair[i].empty()) per_frame->emplace_back(pairs[i].frame, Median(by_pair[i]));
    return px;
  };
  a.relative_registration_centres_px = SummariseDistances(registration(centres_est_from_true, nullptr));
  // Gauss-Newton with a Huber weight over a subsample, 7 parameters about the points' centroid in the
  // estimated frame: translation (CRS units), rotation (angle-axis), log scale.
  std::vector<const Seen*> sample;
  for (std::size_t k = 0; k < seen.size(); k += std::max<std::size_t>(1, seen.size() / 20000)) sample.push_back(&seen[k]);
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const Seen* v : sample) centroid += centres_est_from_true * v->X;
  if (!sample.empty()) centroid /= double(sample.size());
  auto similarity = [&](const Eigen::Matrix<double, 7, 1>& x) {
    const Sim3d delta(std::exp(x[6]), Eigen::Quaterniond(RotationFromAngleAxis(x.segment<3>(3))), Eigen::Vector3d::Zero());
    return Sim3d(1, Eigen::Quaterniond::Identity(), centroid + x.head<3>()) * delta *
           Sim3d(1, Eigen::Quaterniond::Identity(), -centroid) * centres_est_from_true;
  };
  auto residuals = [&](const Eigen::Matrix<double, 7, 1>& x) {
    const Sim3d s = similarity(x);
    Eigen::VectorXd r(2 * sample.size());
    for (std::size_t k = 0; k < sample.size(); ++k) {
      const auto ue = est.intrinsics.Project(pairs[sample[k]->pair].est_cw * (s * sample[k]->X));
      r.segment<2>(2 * k) = ue ? Eigen::Vector2d(*ue - sample[k]->u) : Eigen::Vector2d::Zero();
    }
    return r;
  };
  Eigen::Matrix<double, 7, 1> x = Eigen::Matrix<double, 7, 1>::Zero();
  if (sample.size() >= 10) {
    const double steps[7] = {1e-3, 1e-3, 1e-3, 1e-7, 1e-7, 1e-7, 1e-7};
    for (int iter = 0; iter < 10; ++iter) {
      const Eigen::VectorXd r = residuals(x);
      Eigen::VectorXd w(r.size());
      for (Eigen::Index k = 0; k + 1 < r.size(); k += 2) {
        const double n = r.segment<2>(k).norm();
        w[k] = w[k + 1] = n > 2.0 ? 2.0 / n : 1.0;  // Huber at 2 px
      }
      Eigen::MatrixXd J(r.size(), 7);
      for (int c = 0; c < 7; ++c) {
        Eigen::Matrix<double, 7, 1> xp = x;
        xp[c] += steps[c];
        J.col(c) = (residuals(xp) - r) / steps[c];
      }
      const Eigen::MatrixXd Jw = w.asDiagonal() * J;
      const Eigen::Matrix<double, 7, 1> dx = (Jw.transpose() * J).ldlt().solve(-(Jw.transpose() * r));
      if (!dx.allFinite()) break;
      x += dx;
      if (dx.head<3>().norm() < 1e-5 && dx.tail<4>().norm() < 1e-9) break;
    }
  }
  const Sim3d est_from_true = similarity(x);
  a.true_from_estimated_images = est_from_true.Inverse();
  a.relative_registration_px = SummariseDistances(registration(est_from_true, &a.frame_registration_px));
  a.focal_error_fraction = est.intrinsics.fx() / truth.intrinsics.fx() - 1;
  a.principal_point_error_px = {est.intrinsics.cx() - truth.intrinsics.cx(), est.intrinsics.cy() - truth.intrinsics.cy()};
  a.k1_error = est.intrinsics.params[camera_param::kK1] - truth.intrinsics.params[camera_param::kK1];
  a.k2_error = est.intrinsics.params[camera_param::kK2] - truth.intrinsics.params[camera_param::kK2];
  if (est_mount && true_mount) a.boresight_error_deg = AngleDeg(est_mount->transpose() * *true_mount);
  // Pointing: the same pixels' rays through both cameras, per frame in the world and for the mount in the body.
  const std::vector<Eigen::Vector3d> rays_est = GridRays(est.intrinsics), rays_true = GridRays(truth.intrinsics);
  auto rotated = [](const Eigen::Matrix3d& r, const std::vector<Eigen::Vector3d>& rays) {
    std::vector<Eigen::Vector3d> out;
    for (const Eigen::Vector3d& d : rays) out.push_back(r * d);
    return out;
  };
  std::vector<double> pointing;
  for (const Pair& p : pairs)
    pointing.push_back(RmsAngleDeg(rotated(p.est_cw.RotationMatrix().transpose(), rays_est),
                                   rotated(p.true_cw.RotationMatrix().transpose(), rays_true)));
  a.pointing_error_deg = SummariseDistances(pointing);
  if (est_mount && true_mount) {
    const std::vector<Eigen::Vector3d> body_est = rotated(*est_mount, rays_est);
    a.boresight_pointing_deg = AngleDeg(BestRotation(body_est, rotated(*true_mount, rays_true)));
    std::vector<Eigen::Matrix3d> seen_mounts;  // body_from_camera of each true camera relative to its INS record
    for (const Pair& p : pairs) {
      const auto it = world_from_body_ins.find(p.frame);
      if (it != world_from_body_ins.end()) seen_mounts.push_back(it->second.transpose() * p.true_cw.RotationMatrix().transpose());
    }
    if (!seen_mounts.empty()) {
      const Eigen::Matrix3d seen = MeanRotation(seen_mounts);
      a.boresight_vs_ins_deg = AngleDeg(BestRotation(body_est, rotated(seen, rays_true)));
      a.ins_constant_error_deg = AngleDeg(seen.transpose() * *true_mount);
    }
  }
  return a;
}

nlohmann::ordered_json CameraAccuracy::ToJson() const {
  nlohmann::ordered_json j;
  j["frames"] = frames;
  j["centre_error_m"] = centre_error_m.ToJson();
  j["centre_error_after_similarity_m"] = centre_error_aligned_m.ToJson();
  auto matrix = [](const Sim3d& t) {
    const Eigen::Matrix4d m = t.ToMatrix4();
    nlohmann::ordered_json rows = nlohmann::ordered_json::array();
    for (int r = 0; r < 4; ++r) rows.push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
    return rows;
  };
  j["estimated_frame_vs_true"] = {{"rotation_deg", RotationAngle(true_from_estimated.rotation, Eigen::Quaterniond::Identity()) * 180 / M_PI},
                                  {"scale", true_from_estimated.scale},
                                  {"matrix", matrix(true_from_estimated)},
                                  {"note", "the camera centres' best similarity (true = s R estimated + t; matrix: CRS units)"}};
  // The scene the cameras imply: a focal length short by e images a scene e larger about the stare point.
  j["estimated_frame_vs_true_images"] = {
      {"rotation_deg", RotationAngle(true_from_estimated_images.rotation, Eigen::Quaterniond::Identity()) * 180 / M_PI},
      {"scale", true_from_estimated_images.scale},
      {"matrix", matrix(true_from_estimated_images)},
      {"note", "the 7-DOF alignment that best explains the images (the relative registration's); matrix: true = M estimated, CRS units"}};
  j["attitude_error_deg"] = attitude_error_deg.ToJson();
  j["relative_registration_px"] = relative_registration_px.ToJson();
  j["relative_registration_px"]["note"] =
      "truth points through the estimated vs the true cameras after the 7-DOF alignment that best explains the images";
  j["relative_registration_centres_aligned_px"] = relative_registration_centres_px.ToJson();
  j["relative_registration_centres_aligned_px"]["note"] = "the same after the camera centres' best similarity";
  j["relative_registration_per_frame_px"] = nlohmann::ordered_json::array();
  for (const auto& [frame, median] : frame_registration_px) j["relative_registration_per_frame_px"].push_back({{"frame", frame}, {"median_px", median}});
  j["focal_error_percent"] = 100 * focal_error_fraction;
  j["principal_point_error_px"] = {principal_point_error_px.x(), principal_point_error_px.y()};
  j["k1_error"] = k1_error;
  j["k2_error"] = k2_error;
  if (boresight_error_deg) j["boresight_error_deg"] = *boresight_error_deg;
  j["pointing_error_deg"] = pointing_error_deg.ToJson();
  j["pointing_error_deg"]["note"] = "per frame: RMS angle between the world rays of a 9 x 7 pixel grid through the estimated and the true camera";
  if (boresight_pointing_deg) j["boresight_pointing_error_deg"] = *boresight_pointing_deg;
  if (boresight_vs_ins_deg) {
    j["boresight_vs_ins_deg"] = *boresight_vs_ins_deg;
    j["ins_constant_error_deg"] = *ins_constant_error_deg;
    j["boresight_note"] =
        "boresight_error_deg compares the mount matrices; boresight_pointing_error_deg the rotation between the body-frame rays of a pixel "
        "grid (a principal point offset is a mount rotation in a narrow field of view); boresight_vs_ins_deg the same against the mount the "
        "true cameras have relative to the INS record, averaged over the frames: the true mount turned by the collection's constant INS "
        "error (ins_constant_error_deg), which one collection cannot separate from the mount";
  }
  return j;
}

GpsAgreement EvaluateCentresAgainstGps(const CameraSet& estimated, const Dataset& dataset) {
  const ProjectedCrs crs(dataset.crs);
  std::vector<Eigen::Vector3d> centres, fixes;
  std::vector<std::int64_t> ids;
  for (const FrameRecord& f : dataset.frames) {
    const auto it = estimated.cam_from_world.find(f.id);
    if (!f.gps_ins || it == estimated.cam_from_world.end()) continue;
    ids.push_back(f.id);
    const Rigid3d& c = it->second;
    centres.push_back(-(c.RotationMatrix().transpose() * c.translation) + estimated.origin);
    fixes.push_back(crs.ProjectedFromGeodetic(f.gps_ins->position));
  }
  if (centres.size() < 3)
    throw Error(fmt::format("only {} frames have both a camera and a GPS fix; need 3", centres.size()));
  Eigen::Matrix3Xd a(3, centres.size()), b(3, centres.size());
  for (std::size_t i = 0; i < centres.size(); ++i) a.col(i) = centres[i], b.col(i) = fixes[i];
  const PointSetAgreement agreement = ComparePointSets(a, b);
  GpsAgreement g;
  g.frames = centres.size();
  g.mean_offset_m = agreement.mean_offset;
  std::vector<double> about;
  for (std::size_t i = 0; i < centres.size(); ++i) {
    about.push_back(agreement.about_mean[i].norm());
    g.per_frame.emplace_back(ids[i], agreement.about_mean[i]);
  }
  g.about_mean_m = SummariseDistances(about);
  g.after_similarity_m = SummariseDistances(agreement.after_similarity);
  g.gps_from_estimated = agreement.b_from_a;
  return g;
}

nlohmann::ordered_json GpsAgreement::ToJson() const {
  nlohmann::ordered_json j;
  j["frames"] = frames;
  j["mean_offset_m"] = {mean_offset_m.x(), mean_offset_m.y(), mean_offset_m.z()};
  j["about_mean_m"] = about_mean_m.ToJson();
  j["after_similarity_m"] = after_similarity_m.ToJson();
  j["similarity_scale"] = gps_from_estimated.scale;
  j["similarity_rotation_deg"] = RadToDeg(Eigen::AngleAxisd(gps_from_estimated.rotation).angle());
  nlohmann::ordered_json pf = nlohmann::ordered_json::array();
  for (const auto& [id, d] : per_frame) pf.push_back({{"frame", id}, {"about_mean_m", {d.x(), d.y(), d.z()}}});
  j["per_frame"] = pf;
  j["note"] = "camera centres against the dataset's GPS fixes, matched by frame id";
  return j;
}

std::vector<Eigen::Vector3d> TruthSurfacePoints(const std::filesystem::path& truth_cameras) {
  std::vector<Eigen::Vector3d> points;
  const std::filesystem::path truth_mesh = truth_cameras.parent_path() / "mesh.ply";
  if (!std::filesystem::exists(truth_mesh)) return points;
  const TriangleMesh m = ReadPlyMesh(truth_mesh);
  for (std::size_t i = 0; i < m.vertices.size(); i += std::max<std::size_t>(1, m.vertices.size() / 3000)) points.push_back(m.vertices[i]);
  return points;
}

Sim3d TrueFromCalibratedFrame(const std::filesystem::path& cameras, const std::filesystem::path& truth_cameras) {
  const std::vector<Eigen::Vector3d> points = TruthSurfacePoints(truth_cameras);
  if (points.empty()) throw Error(fmt::format("{}: no truth mesh beside it (mesh.ply) for the points the images are compared on", truth_cameras.string()));
  return EvaluateCameras(ReadCameraSet(cameras), ReadCameraSet(truth_cameras), points).true_from_estimated_images;
}

}  // namespace wami
