// Full-orbit sparse bundle adjustment with GPS/INS priors (paper section 2.1), on Ceres.
//
// Camera model of frame k (world = dataset CRS - origin):
//   world_from_camera_k = A_k * Exp(delta_k) * Exp(boresight) * M
// with A_k = GridFromEnu * EnuFromNed * NedFromBody(INS attitude k) (fixed, from the metadata),
// delta_k the frame's attitude correction (INS error; prior N(0, attitude_sigma)), boresight the one
// sensor-to-airframe correction shared by all frames (no prior), M the nominal body_from_camera; the
// camera centre C_k has the GPS prior N(gps_k, gps_sigma); `attitude_links` tie the corrections of
// frames close in time (the INS drift model), `centre_links` their centres (the GPS's drift model).
// Intrinsics (focal, principal point, k1, k2) are shared. Reprojection residuals use a robust (Huber)
// loss; the solver is Schur-based.
#pragma once

#include <Eigen/Core>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "wami/geometry/rigid3.h"
#include "wami/sensor/camera.h"

namespace wami {

struct BundleFrame {
  Eigen::Matrix3d world_from_body_ins = Eigen::Matrix3d::Identity();  // A_k
  Eigen::Vector3d gps_centre = Eigen::Vector3d::Zero();               // world frame
  double gps_sigma_m = 3.0;
  double attitude_sigma_rad = 0.005;
  Eigen::Vector3d attitude_correction = Eigen::Vector3d::Zero();  // delta_k (angle-axis), estimated
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();               // C_k, estimated
  Eigen::Vector3d attitude_prior = Eigen::Vector3d::Zero();       // mean of delta_k's prior (0: the INS as recorded)
  bool fixed = false;  // held at its current pose (a camera already solved), no priors
};

// The camera of a frame whose sensor sits at `body_from_camera` in its body: world_from_camera =
// A * Exp(delta) * body_from_camera, centred at C.
Rigid3d CamFromWorld(const BundleFrame& frame, const Eigen::Matrix3d& body_from_camera);

// The INS drift model between two frames: their attitude corrections differ by N(0, sigma) (the INS
// is accurate from frame to frame and drifts slowly; paper section 2.1).
struct AttitudeLink {
  int a = 0, b = 0;  // frame indices
  double sigma_rad = 0;
};

// The link sigma of two navigation records (INS attitude, radians; GPS position, metres) dt seconds
// apart: white noise on each, a random walk between them.
double DriftLinkSigma(double white, double walk_per_sqrt_s, double dt_s);

// The GPS drift model between two frames: the GPS's own displacement between them is accurate to
// sigma (its error is white noise on each record and a slowly varying bias, a random walk over
// seconds), so C_b - C_a ~ N(gps_b - gps_a, sigma) where the independent priors allow metres.
struct CentreLink {
  int a = 0, b = 0;  // frame indices
  Eigen::Vector3d gps_b_minus_a = Eigen::Vector3d::Zero();  // world frame
  double sigma_m = 0;
};

struct BundleObservation {
  int frame = 0, point = 0;
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();
  double weight = 1;  // 1 / its noise relative to a plain keypoint's (its residual is multiplied by this)
};

struct BundleProblem {
  Camera intrinsics;                                               // estimated (fx = fy)
  Eigen::Vector2d distortion_prior_mean = Eigen::Vector2d::Zero();  // k1, k2 the priors pull towards (the nominal)
  Eigen::Matrix3d body_from_camera_nominal = Eigen::Matrix3d::Identity();  // M
  Eigen::Vector3d boresight = Eigen::Vector3d::Zero();             // angle-axis in the body frame, estimated
  std::vector<BundleFrame> frames;
  std::vector<Eigen::Vector3d> points;                             // world frame, estimated
  std::vector<BundleObservation> observations;
  std::vector<AttitudeLink> attitude_links;                        // drift-model priors between frames
  std::vector<CentreLink> centre_links;                            // GPS drift-model priors between frames

  Rigid3d CamFromWorld(int frame) const;
  Eigen::Matrix3d BodyFromCamera() const;  // Exp(boresight) * M
  // Reprojection residual norms (pixels) of every observation with the current estimate.
  std::vector<double> ResidualsPx() const;
};

struct BundleOptions {
  bool refine_focal = true;
  bool refine_principal_point = false;  // narrow-FOV WAMI: the principal point trades for attitude
  bool refine_distortion = true;   // k1, k2
  bool refine_boresight = true;
  double k1_sigma = 0.3;           // weak priors pulling k1, k2 towards the nominal (narrow fields of view barely see them)
  double k2_sigma = 1.0;
  // The k2 prior's 1-sigma is also at most this many pixels of k2's displacement of the farthest image
  // corner: in a wide field of view k1 and k2 trade, and feature biases drive k2 to tens of pixels.
  double k2_corner_sigma_px = 1.0;
  // A prior on the focal length (pixels), e.g. from a lab calibration or from the scale a georegistration
  // to LIDAR found for a model made with these cameras (docs/calibrate.md); sigma 0: none.
  double focal_prior_px = 0;
  double focal_prior_sigma_px = 0;
  double coarse_loss_px = 30.0;    // Huber scale of the first pass (metadata errors are tens of pixels)
  double fine_loss_px = 1.5;       // Huber scale of the second pass, after dropping outliers
  double outlier_px = 4.0;         // observations beyond this after the first pass are dropped
  int max_iterations = 100;        // per pass
  int threads = 1;
  bool uncertainty = true;         // the intrinsics' and boresight's 1-sigma from the final adjustment's covariance
  void Check() const;              // throws InvalidOption naming the field
};

// 1-sigma of the shared parameters from the final adjustment's covariance (Ceres, at the solution,
// the robust loss applied), with the observation noise taken to be the final RMS: what the tie points
// and priors determine, not the bias of features whose position depends on the view. NaN where the
// parameter was held, or the covariance could not be computed (`computed` false).
struct BundleUncertainty {
  bool computed = false;
  double focal_px = std::numeric_limits<double>::quiet_NaN();
  double k1 = std::numeric_limits<double>::quiet_NaN(), k2 = std::numeric_limits<double>::quiet_NaN();
  Eigen::Vector3d boresight_rad = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());  // about body x, y, z
  double seconds = 0;
};

// The 1-sigma of the k2 prior for `camera`: k2_sigma, or tighter where k2 = 1 moves the image corner
// farthest from the principal point by more than k2_sigma / k2_corner_sigma_px pixels (a wide field of view).
double EffectiveK2Sigma(const BundleOptions& options, const Camera& camera);

struct BundleSummary {
  double k2_sigma = 0;  // the k2 prior's 1-sigma used (EffectiveK2Sigma at the start)
  double initial_rms_px = 0, final_rms_px = 0;
  int observations = 0, dropped = 0, iterations = 0;
  bool converged = false;
  double seconds = 0;
  BundleUncertainty uncertainty;
};

// Refines the free frames, the points and (as the options say) the intrinsics and boresight; frames
// marked `fixed` anchor the solution where they are (a local adjustment next to solved cameras).
BundleSummary AdjustBundle(const BundleOptions& options, BundleProblem* problem);

// One frame's pose against fixed world points (the adjusted tie points), with the model's intrinsics
// and boresight fixed: `frame`'s attitude correction and centre are refined from their current values,
// under the priors N(attitude_prior, frame->attitude_sigma_rad) and N(frame->gps_centre,
// frame->gps_sigma_m). Two passes (coarse then fine Huber scale, observations beyond outlier_px dropped
// between them), as AdjustBundle. `weights` (optional, one per point): the observations' weights, as
// BundleObservation::weight.
struct ResectionSummary {
  int observations = 0, kept = 0;
  double initial_rms_px = 0, final_rms_px = 0;  // over the kept observations
};
ResectionSummary ResectFrame(const BundleOptions& options, const BundleProblem& model, const Eigen::Vector3d& attitude_prior,
                             const std::vector<Eigen::Vector3d>& points, const std::vector<Eigen::Vector2d>& pixels,
                             BundleFrame* frame, const std::vector<double>* weights = nullptr);

// Least-squares point closest to the rays of the cameras; nullopt when the rays are (nearly) parallel.
std::optional<Eigen::Vector3d> TriangulateRays(const std::vector<Eigen::Vector3d>& centres,
                                               const std::vector<Eigen::Vector3d>& directions);

}  // namespace wami
