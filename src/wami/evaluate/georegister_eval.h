// Accuracy of a georegistration against simulator truth (evaluation only).
//
// Two truths, because a reconstruction is not exactly a similarity of the true scene:
// - the model's best fit to the simulator's true surface (a dense DSM, registered with the same
//   algorithm and no bootstrap): the reconstruction's own tilt and scale errors are in that fit, so they
//   do not count against the registration; it is where the model's shape belongs;
// - given the calibrated frame's alignment to the true one (TrueFromCalibratedFrame), where the imagery
//   puts things: what the registered cameras need, and what a 3D-to-2D registration sees (the texture
//   lies where the cameras put it, whatever the mesh's shape errors).
// CRS units in, metres out.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>

#include "wami/geometry/rigid3.h"
#include "wami/georegister/georegister.h"

namespace wami {

// A 3D-to-2D (ortho) registration's horizontal shift at its pivot (CRS), to score as well.
struct OrthoShift {
  Eigen::Vector2d translation_m = Eigen::Vector2d::Zero();
  Eigen::Vector3d pivot = Eigen::Vector3d::Zero();
};

// `ref_from_model`: the registration to score (transform.json), `model_mesh` the unregistered model it
// applies to. Reports the model frame's own offset, rotation and scale against the truth, and the
// registration's horizontal / vertical RMS over the model's points, rotation and scale error; with
// `true_from_frame` the same against the calibrated frame's alignment (`vs_calibrated_frame`), and there
// too `frame_registration` (georegister_report.json's: what the registered cameras are moved by) scored
// against it (`vs_calibrated_frame.frame_registration`).
nlohmann::ordered_json EvaluateGeoregistration(const GeoregisterOptions& options, const std::filesystem::path& model_mesh,
                                               const Sim3d& ref_from_model, const std::filesystem::path& truth_dsm,
                                               const std::optional<OrthoShift>& ortho = std::nullopt, int threads = 0,
                                               const std::optional<Sim3d>& true_from_frame = std::nullopt,
                                               const std::optional<Sim3d>& frame_registration = std::nullopt);

}  // namespace wami
