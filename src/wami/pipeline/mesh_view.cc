#include "wami/pipeline/mesh_view.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "wami/core/error.h"
#include "wami/raycast/ray_scene.h"

namespace wami {

cv::Mat RenderMeshView(const TriangleMesh& mesh, double azimuth_deg, double elevation_deg, int width) {
  if (mesh.vertices.empty() || mesh.faces.empty() || width < 8) return cv::Mat(8, 8, CV_8UC3, cv::Scalar(40, 40, 40));
  const Eigen::Vector3d centre = mesh.Bounds().center();
  std::vector<Eigen::Vector3f> v(mesh.vertices.size());
  std::vector<float> z(mesh.vertices.size());
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = (mesh.vertices[i] - centre).cast<float>(), z[i] = v[i].z();
  std::sort(z.begin(), z.end());
  const float z_lo = z[z.size() / 50], z_hi = std::max(z[z.size() * 49 / 50], z_lo + 1e-3f);
  const RayScene scene(v, mesh.faces);

  const double az = azimuth_deg * M_PI / 180, el = elevation_deg * M_PI / 180;
  const Eigen::Vector3f to_viewer(float(std::sin(az) * std::cos(el)), float(std::cos(az) * std::cos(el)), float(std::sin(el)));
  const Eigen::Vector3f forward = -to_viewer;
  const Eigen::Vector3f right = forward.cross(Eigen::Vector3f::UnitZ()).normalized();
  const Eigen::Vector3f up = right.cross(forward);
  float r_lo = 1e30f, r_hi = -1e30f, u_lo = 1e30f, u_hi = -1e30f;
  for (const auto& p : v) {
    r_lo = std::min(r_lo, p.dot(right)), r_hi = std::max(r_hi, p.dot(right));
    u_lo = std::min(u_lo, p.dot(up)), u_hi = std::max(u_hi, p.dot(up));
  }
  const float pixel = (r_hi - r_lo) / float(width);
  const int height = std::clamp(int(std::ceil((u_hi - u_lo) / pixel)), 8, 4 * width);
  const float back = 4 * (r_hi - r_lo + u_hi - u_lo);
  const Eigen::Vector3f sun = Eigen::Vector3f(-0.5f, 0.5f, 0.7071f).normalized();

  cv::Mat grey(1, 256, CV_8UC1);
  for (int i = 0; i < 256; ++i) grey.at<std::uint8_t>(0, i) = std::uint8_t(i);
  cv::Mat lut;
  cv::applyColorMap(grey, lut, cv::COLORMAP_TURBO);
  cv::Mat image(height, width, CV_8UC3, cv::Scalar(40, 40, 40));
  for (int row = 0; row < height; ++row)
    for (int col = 0; col < width; ++col) {
      const Eigen::Vector3f origin = right * (r_lo + (col + 0.5f) * pixel) + up * (u_hi - (row + 0.5f) * pixel) - forward * back;
      const RayHit hit = scene.Intersect(origin, forward);
      if (!hit.valid()) continue;
      const float hz = (origin + forward * hit.t).z();
      const int idx = std::clamp(int((hz - z_lo) / (z_hi - z_lo) * 255.0f), 0, 255);
      const float shade = 0.35f + 0.65f * std::max(0.0f, std::abs(hit.normal.dot(sun)));
      const cv::Vec3b c = lut.at<cv::Vec3b>(0, idx);
      image.at<cv::Vec3b>(row, col) = cv::Vec3b(std::uint8_t(c[0] * shade), std::uint8_t(c[1] * shade), std::uint8_t(c[2] * shade));
    }
  return image;
}

}  // namespace wami
