// Reconstruction accuracy, uncertainty calibration and throughput on a simulated collection, against its
// truth (docs/benchmarks.md). Usage:
//   wami_eval_reconstruct SIM_DIR [CAMERAS_JSON] [option=value ...]
// CAMERAS_JSON defaults to the truth cameras (SIM_DIR/truth/truth.json); options are reconstruct's
// (e.g. references=4 filter.particles=24). Prints one JSON object. With cloud=CLOUD.ply (a `wami
// reconstruct` cloud of the same collection) the filter and fusion are skipped: only the surface options
// (surface.*) are applied to that cloud and its mesh scored, to study the gridding alone. With
// posts=FILE.csv every LIDAR-like post is written (x, y, truth z, distance to the mesh, DEM z and LE90,
// class, hole-filled), for error maps.
#include <fstream>
#include <iostream>

#include "option_args.h"
#include "wami/core/error.h"
#include "wami/core/option_fields.h"
#include "wami/evaluate/reconstruction_eval.h"
#include "wami/io/dataset_io.h"
#include "wami/io/ply.h"
#include "wami/reconstruct/surface.h"
#include "wami/reconstruct/reconstruct.h"

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: wami_eval_reconstruct SIM_DIR [CAMERAS_JSON] [option=value ...]\n";
    return 2;
  }
  try {
    const std::filesystem::path sim = argv[1];
    std::filesystem::path cameras_path = sim / "truth" / "truth.json";
    wami::ReconstructOptions options;
    std::filesystem::path cloud_path, posts_path;
    for (int i = 2; i < argc; ++i) {
      const std::string arg = argv[i];
      if (arg.rfind("cloud=", 0) == 0) cloud_path = arg.substr(6);
      else if (arg.rfind("posts=", 0) == 0) posts_path = arg.substr(6);
      else if (!wami::bench::SetOptionArg(options, argv[i])) cameras_path = argv[i];
    }
    const wami::Dataset ds = wami::ReadDataset(sim);
    wami::ReconstructResult r;
    if (cloud_path.empty()) {
      r = wami::Reconstruct(options, ds, wami::ReadCameraSet(cameras_path), 0);
    } else {
      r.cloud = wami::ReadPlyPointCloud(cloud_path);
      for (auto& p : r.cloud.xyz) p -= ds.origin;  // the world frame, as the stage grids it
      r.grid = wami::GridCloud(options.surface, r.cloud);
      r.mesh = wami::MeshFromGrid(r.grid);
    }
    const wami::TruthSurface truth = wami::ReadTruthSurface(sim / "truth" / "mesh.ply", ds.origin);
    std::vector<Eigen::Vector3f> v(truth.mesh.vertices.size());
    for (std::size_t i = 0; i < v.size(); ++i) v[i] = truth.mesh.vertices[i].cast<float>();
    const wami::RayScene truth_scene(v, truth.mesh.faces);
    nlohmann::ordered_json j;
    j["cameras"] = cameras_path.string();
    j["options"] = wami::FieldsToJson(wami::ListFields(options));
    j["report"] = r.report.ToJson();
    std::vector<wami::MeshPost> posts;
    j["mesh_vs_truth"] = wami::EvaluateMesh(r.mesh, r.grid, truth, 2.1336, posts_path.empty() ? nullptr : &posts).ToJson();
    if (!posts_path.empty()) {
      std::ofstream out(posts_path);
      out << "x,y,truth_z,distance_m,dem_z,dem_le90,class,hole_filled\n";
      for (const auto& p : posts)
        out << p.x << ',' << p.y << ',' << p.truth_z << ',' << p.distance_m << ',' << p.dem_z << ',' << p.dem_le90 << ','
            << int(p.surface_class) << ',' << int(p.hole_filled) << '\n';
      if (!out) throw wami::FileError(posts_path, "cannot write");
    }
    nlohmann::ordered_json maps = nlohmann::ordered_json::array();
    for (const auto& m : r.depth_maps) {
      auto e = wami::EvaluateDepthMap(m, truth_scene, 2).ToJson();
      e["frame"] = m.frame_id;
      maps.push_back(e);
    }
    j["depth_maps_vs_truth"] = maps;
    // Pooled over the maps: every pixel, and the confident ones the fusion keeps (LE90 <= fusion.max_le90_m).
    std::vector<const wami::DepthMap*> all;
    for (const auto& m : r.depth_maps) all.push_back(&m);
    if (!all.empty()) {
      j["depth_maps_pooled"] = wami::EvaluateDepthMaps(all, truth_scene, 2).ToJson();
      j["depth_maps_pooled_confident"] =
          wami::EvaluateDepthMaps(all, truth_scene, 2, options.fusion.max_le90_m).ToJson();
    }
    std::cout << j.dump(2) << "\n";
  } catch (const std::exception& e) {
    std::cerr << "wami_eval_reconstruct: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
