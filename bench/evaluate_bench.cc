// LIDAR-to-mesh speed (docs/benchmarks.md, issue #8): 1 M LIDAR points against a 2 M-triangle mesh.
//
//   wami_bench_evaluate [--export DIR] [method=exact|three_nearest] [name=value ...]
//
// The mesh: a 1000 x 1000 m grid of 1 m cells (2 M triangles) over an undulating town (flat-roofed
// blocks); the points: 1 M random positions 0.3 m (s.d.) off that surface. Prints the median of three
// runs. --export DIR writes mesh.ply, lidar.ply and our distances (wami_distances.txt, one per point in
// cloud order) for a cross-check with CloudCompare's C2M_DIST.
#include <fmt/format.h>

#include <algorithm>
#include <fstream>
#include <iostream>

#include "option_args.h"
#include "wami/core/random.h"
#include "wami/evaluate/lidar_to_mesh.h"
#include "wami/georegister/test_town.h"
#include "wami/io/ply.h"

using namespace wami;

int main(int argc, char** argv) {
  try {
    LidarToMeshOptions options;
    std::string export_dir;
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      if (a == "--export" && i + 1 < argc) export_dir = argv[++i];
      else if (!bench::SetOptionArg(options, a)) throw InvalidOption("unknown argument " + a);
    }
    const Town town = MakeTown(500, 500, 9);
    const Eigen::Vector3d origin(500000, 4400000, 0);
    const int n = 1000;
    TriangleMesh mesh;
    mesh.crs_wkt = "EPSG:32617";
    for (int j = 0; j <= n; ++j)
      for (int i = 0; i <= n; ++i) mesh.vertices.push_back(origin + Eigen::Vector3d(i - 500.0, j - 500.0, town.Height(i - 500.0, j - 500.0)));
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const std::uint32_t a = j * (n + 1) + i, b = a + 1, c = a + (n + 1), d = c + 1;
        mesh.faces.push_back({a, b, d});
        mesh.faces.push_back({a, d, c});
      }
    PointCloud lidar;
    lidar.crs_wkt = mesh.crs_wkt;
    Rng rng(3);
    for (int k = 0; k < 1000000; ++k) {
      const double x = rng.Uniform(-499, 499), y = rng.Uniform(-499, 499);
      lidar.xyz.push_back(origin + Eigen::Vector3d(x, y, town.Height(x, y) + rng.Normal(0.3)));
    }
    std::vector<double> times;
    LidarToMeshResult r;
    for (int run = 0; run < 3; ++run) {
      r = LidarToMesh(options, mesh, lidar);
      times.push_back(r.seconds);
    }
    std::sort(times.begin(), times.end());
    fmt::print("{}: {} points against {} triangles: median {:.3f} s ({:.2f} M points/s); distance median {:.4f} m, mean {:.4f} m\n",
               options.method, lidar.size(), mesh.faces.size(), times[1], lidar.size() / times[1] / 1e6, r.distance.median, r.distance.mean);
    if (!export_dir.empty()) {
      std::filesystem::create_directories(export_dir);
      WritePlyMesh(std::filesystem::path(export_dir) / "mesh.ply", mesh);
      WritePlyPointCloud(std::filesystem::path(export_dir) / "lidar.ply", lidar);
      std::ofstream out(std::filesystem::path(export_dir) / "wami_distances.txt");
      std::vector<float> all(lidar.size(), std::numeric_limits<float>::quiet_NaN());
      for (std::size_t k = 0; k < r.indices.size(); ++k) all[r.indices[k]] = r.distances[k];
      for (float d : all) out << fmt::format("{:.6f}\n", d);
    }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "wami_bench_evaluate: " << e.what() << "\n";
    return 1;
  }
}
