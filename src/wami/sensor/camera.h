// Camera intrinsics: the OpenCV/COLMAP "OPENCV" model plus k3 (fx, fy, cx, cy, k1, k2, p1, p2, k3).
//
// Frames and units (docs/conventions.md):
// - camera frame: x right, y down, z along the optical axis (forward), metres;
// - pixel coordinates: u right, v down, the centre of the top-left pixel at (0, 0) (OpenCV convention;
//   COLMAP files add 0.5, see io/colmap);
// - fx, fy, cx, cy in pixels; distortion acts on normalised coordinates (x/z, y/z).
// The templated free functions take a raw parameter array so Ceres autodiff can use them.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <optional>
#include <string>

namespace wami {

namespace camera_param {
enum Index { kFx = 0, kFy, kCx, kCy, kK1, kK2, kP1, kP2, kK3, kCount };
}

// Normalised undistorted (x, y) -> normalised distorted (xd, yd). Brown-Conrady as in OpenCV.
template <typename T>
inline void DistortNormalized(const T* params, const T& x, const T& y, T* xd, T* yd) {
  using namespace camera_param;
  const T r2 = x * x + y * y;
  const T radial = T(1) + r2 * (params[kK1] + r2 * (params[kK2] + r2 * params[kK3]));
  const T xy = x * y;
  *xd = x * radial + T(2) * params[kP1] * xy + params[kP2] * (r2 + T(2) * x * x);
  *yd = y * radial + params[kP1] * (r2 + T(2) * y * y) + T(2) * params[kP2] * xy;
}

// Camera-frame point -> pixel. The caller ensures p_cam[2] > 0.
template <typename T>
inline void ProjectToPixel(const T* params, const T* p_cam, T* pixel) {
  using namespace camera_param;
  const T x = p_cam[0] / p_cam[2];
  const T y = p_cam[1] / p_cam[2];
  T xd, yd;
  DistortNormalized(params, x, y, &xd, &yd);
  pixel[0] = params[kFx] * xd + params[kCx];
  pixel[1] = params[kFy] * yd + params[kCy];
}

struct Camera {
  int width = 0;   // pixels
  int height = 0;  // pixels
  std::array<double, camera_param::kCount> params{};  // fx fy cx cy k1 k2 p1 p2 k3
  double pixel_pitch_m = 0.0;                          // physical pixel size; 0 when unknown

  static Camera Pinhole(int width, int height, double focal_px, double cx, double cy);

  double fx() const { return params[camera_param::kFx]; }
  double fy() const { return params[camera_param::kFy]; }
  double cx() const { return params[camera_param::kCx]; }
  double cy() const { return params[camera_param::kCy]; }
  // Focal length in metres (needs pixel_pitch_m).
  double FocalLengthM() const { return fx() * pixel_pitch_m; }

  // Pixel of a camera-frame point; nullopt when the point is not in front of the camera.
  std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& p_cam) const;
  // Unit-length ray direction, in the camera frame, through a pixel (undoes distortion).
  Eigen::Vector3d Unproject(const Eigen::Vector2d& pixel) const;
  // Normalised distorted -> undistorted coordinates by Newton iteration (converges to < 1e-12).
  Eigen::Vector2d UndistortNormalized(const Eigen::Vector2d& distorted) const;
  bool InImage(const Eigen::Vector2d& pixel, double margin = 0.0) const;

  // Throws InvalidOption-style wami::Error naming the field when the model is unusable
  // (non-positive size or focal, non-finite values).
  void Check(const std::string& where) const;
};

}  // namespace wami
