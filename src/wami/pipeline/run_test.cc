#include "wami/pipeline/run.h"

#include <gtest/gtest.h>

#include <regex>

#include "wami/core/error.h"
#include "wami/core/file_util.h"
#include "wami/core/testing.h"
#include "wami/io/image.h"

namespace wami {
namespace {

namespace fs = std::filesystem;

RunOptions Tiny(const fs::path& out) {
  RunOptions o;
  o.preset = "test";
  o.sim_overrides = {{"orbit.frames", "8"}, {"orbit.frame_rate_hz", "0.15"}};
  o.out = out.string();
  o.threads = 2;
  return o;
}

const StageRecord& Stage(const RunReport& r, const std::string& name) {
  for (const StageRecord& s : r.stages)
    if (s.name == name) return s;
  throw std::runtime_error("no stage " + name);
}

TEST(Run, SimulatesReportsAndResumesWithoutRecomputing) {
  testing::TempDir dir;
  const RunReport first = RunPipeline(Tiny(dir.path()));
  EXPECT_EQ(Stage(first, "simulate").status, "done");
  EXPECT_EQ(Stage(first, "dataset").status, "done");
  EXPECT_EQ(Stage(first, "calibrate").status, "done");
  // Frames between keyframes get cameras of their own, and the cameras register the images.
  const auto& between = Stage(first, "calibrate").summary["between_keyframes"];
  EXPECT_GT(between["frames"].get<int>(), 0);
  EXPECT_EQ(between["resected"].get<int>(), between["frames"].get<int>()) << between.dump();
  // The focal length check against the LIDAR ran (a first reconstruction georegistered), and says
  // what it found and did; the big intermediate files are gone.
  const auto& from_lidar = Stage(first, "calibrate").summary["lidar_focal"];
  ASSERT_TRUE(from_lidar.contains("applied")) << from_lidar.dump();
  EXPECT_TRUE(from_lidar["registration_scale"].is_number()) << from_lidar.dump();
  EXPECT_FALSE(from_lidar.value("note", std::string()).empty());
  EXPECT_TRUE(fs::exists(dir / "calibrate/lidar_focal/georegister/transform.json"));
  EXPECT_FALSE(fs::exists(dir / "calibrate/lidar_focal/mesh.ply"));
  EXPECT_FALSE(fs::exists(dir / "calibrate/lidar_focal/ortho.tif"));
  EXPECT_TRUE(from_lidar["scale_from"].is_string()) << from_lidar.dump();
  EXPECT_TRUE(from_lidar["registration_scale_3d"].is_number()) << from_lidar.dump();
  EXPECT_FALSE(fs::exists(dir / "calibrate/lidar_focal/georegister/model_registered.ply"));
  EXPECT_NEAR(from_lidar["focal_px"].get<double>(), Stage(first, "calibrate").summary["intrinsics"]["params"][0].get<double>(), 1e-9);
  EXPECT_EQ(Stage(first, "reconstruct").status, "done");
  EXPECT_EQ(Stage(first, "texture").status, "done");
  EXPECT_EQ(Stage(first, "georegister").status, "done");
  EXPECT_TRUE(fs::exists(dir / "georegister/transform.json"));
  EXPECT_TRUE(Stage(first, "georegister").summary["vs_truth"].contains("horizontal_rms_m"));
  EXPECT_TRUE(Stage(first, "georegister").summary["vs_truth"]["vs_calibrated_frame"].contains("horizontal_rms_m"));
  EXPECT_EQ(Stage(first, "evaluate").status, "done");
  EXPECT_TRUE(Stage(first, "evaluate").summary["mesh_registered"].get<bool>());
  EXPECT_GT(Stage(first, "evaluate").summary["lidar_to_mesh"]["evaluated"].get<int>(), 100);
  const auto& cams = Stage(first, "evaluate").summary["cameras"];
  std::printf("tiny run: relative registration %.3f px median (%.3f px after the centres' similarity)\n",
              cams["relative_registration_px"]["median_m"].get<double>(),
              cams["relative_registration_centres_aligned_px"]["median_m"].get<double>());
  EXPECT_LT(cams["relative_registration_px"]["median_m"].get<double>(), 0.5);
  // The georegistered cameras are scored too (in the frame the registration moved them to), and the
  // registration they were moved by; their mount is turned only by a confident ortho's rotation.
  EXPECT_TRUE(Stage(first, "evaluate").summary["cameras_registered"].contains("estimated_frame_vs_true_images"));
  EXPECT_TRUE(Stage(first, "georegister").summary["vs_truth"]["vs_calibrated_frame"].contains("frame_registration"));
  const nlohmann::ordered_json& georegistered = Stage(first, "georegister").summary;
  EXPECT_EQ(georegistered["frame_registration"]["mount_turned"].get<bool>(),
            georegistered.contains("georegister_2d") && georegistered["georegister_2d"].value("agrees_with_3d", false));
  // The depth maps' uncertainty against the truth, after the georegistration: neither vacuous nor void.
  const auto& uncertainty = Stage(first, "evaluate").summary["uncertainty"];
  EXPECT_TRUE(uncertainty["georegistered"].get<bool>());
  EXPECT_GT(uncertainty["pooled"]["pixels"].get<int>(), 1000);
  EXPECT_GT(uncertainty["pooled"]["inside_depth_interval_90"].get<double>(), 0.3);
  EXPECT_TRUE(fs::exists(dir / "evaluate" / "uncertainty_calibration.png"));
  EXPECT_TRUE(Stage(first, "evaluate").summary["lidar_to_mesh"].contains("distance_by_class"));
  EXPECT_TRUE(fs::exists(dir / "calibrate/cameras.json"));
  EXPECT_TRUE(fs::exists(dir / "reconstruct/mesh.ply"));
  EXPECT_GT(Stage(first, "reconstruct").summary["points"].get<int>(), 1000);
  EXPECT_TRUE(Stage(first, "reconstruct").summary.contains("vs_truth"));
  EXPECT_TRUE(fs::exists(dir / "texture/ortho.tif"));
  EXPECT_GT(Stage(first, "texture").summary["observed_area_fraction"].get<double>(), 0.5);
  EXPECT_TRUE(Stage(first, "texture").summary["true_ortho_vs_truth"].contains("median_abs_grey"));
  EXPECT_EQ(Stage(first, "detect").status, "done");
  EXPECT_TRUE(fs::exists(dir / "detect/detections.geojson"));
  EXPECT_TRUE(Stage(first, "detect").summary["vs_truth"].contains("pd_vehicle"));
  EXPECT_TRUE(Stage(first, "detect").summary["positions_georegistered"].get<bool>());
  // Their horizontal from the ortho registration where it ran and agrees with the 3D one, else the 3D one's.
  const bool ortho_agrees = Stage(first, "georegister").summary.contains("georegister_2d") &&
                            Stage(first, "georegister").summary["georegister_2d"].value("agrees_with_3d", false);
  EXPECT_EQ(Stage(first, "detect").summary["positions_horizontal_from"].get<std::string>().rfind(ortho_agrees ? "3d-to-2d" : "3d", 0), 0u);
  ASSERT_TRUE(fs::exists(dir / "report.html"));
  ASSERT_TRUE(fs::exists(dir / "summary.json"));
  const auto frame_time = fs::last_write_time(dir / "sim/frames/frame_000000.png");

  // Every picture the page shows exists and decodes; no external resources.
  const std::string html = ReadFileText(dir / "report.html");
  const std::regex src("src=\"([^\"]+)\"");
  int images = 0;
  for (auto it = std::sregex_iterator(html.begin(), html.end(), src); it != std::sregex_iterator(); ++it) {
    const std::string file = (*it)[1];
    EXPECT_EQ(file.find("://"), std::string::npos) << file;
    EXPECT_NO_THROW(ReadImage(dir / file)) << file;
    ++images;
  }
  EXPECT_GE(images, 17);  // with the DEM, mesh view, textured view, true ortho, georegistration grids, metric surface and
                          // residual, the LIDAR histogram and error map, a detection overlay and its depth map
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_NE(html.find("Pd by true speed"), std::string::npos);

  // Again: the simulation is up to date and its files are untouched.
  const RunReport second = RunPipeline(Tiny(dir.path()));
  EXPECT_EQ(Stage(second, "simulate").status, "up to date");
  EXPECT_EQ(Stage(second, "calibrate").status, "up to date");
  EXPECT_EQ(Stage(second, "reconstruct").status, "up to date");
  EXPECT_EQ(Stage(second, "texture").status, "up to date");
  EXPECT_EQ(Stage(second, "detect").status, "up to date");
  EXPECT_EQ(Stage(second, "georegister").status, "up to date");
  EXPECT_EQ(Stage(second, "evaluate").status, "up to date");
  EXPECT_EQ(fs::last_write_time(dir / "sim/frames/frame_000000.png"), frame_time);
  EXPECT_EQ(Stage(second, "simulate").summary["frames"], 8);

  // Another seed is another input: recomputed.
  RunOptions other = Tiny(dir.path());
  other.sim_overrides.emplace_back("seed", "9");
  EXPECT_EQ(Stage(RunPipeline(other), "simulate").status, "done");

  // A run killed before the stage recorded its state (state file missing) or an output removed:
  // recomputed. --force: recomputed.
  fs::remove(dir / "run_state/simulate.json");
  EXPECT_EQ(Stage(RunPipeline(other), "simulate").status, "done");
  fs::remove(dir / "sim/dataset.json");
  EXPECT_EQ(Stage(RunPipeline(other), "simulate").status, "done");
  other.force = true;
  EXPECT_EQ(Stage(RunPipeline(other), "simulate").status, "done");
  // A damaged state file is not trusted.
  testing::WriteBytes(dir / "run_state/simulate.json", "{garbage");
  other.force = false;
  EXPECT_EQ(Stage(RunPipeline(other), "simulate").status, "done");
}

TEST(Run, RunsOnAnExistingDatasetAndRefusesBadInput) {
  testing::TempDir sim, out;
  RunOptions tiny = Tiny(sim.path());
  tiny.lidar_focal = false;
  RunPipeline(tiny);
  RunOptions o;
  o.dataset = (sim / "sim").string();
  o.out = out.path().string();
  o.lidar_focal = false;
  const RunReport r = RunPipeline(o);
  EXPECT_EQ(r.stages.front().name, "dataset");
  EXPECT_FALSE(Stage(r, "calibrate").summary.contains("lidar_focal"));
  EXPECT_TRUE(fs::exists(out / "report.html"));

  RunOptions missing;
  missing.dataset = (out / "nowhere").string();
  missing.out = (out / "o").string();
  EXPECT_THROW(RunPipeline(missing), FileError);
  RunOptions both = Tiny(out / "p");
  both.dataset = o.dataset;
  EXPECT_THROW(RunPipeline(both), InvalidOption);
  RunOptions neither;
  neither.out = (out / "q").string();
  EXPECT_THROW(RunPipeline(neither), InvalidOption);
}

TEST(Run, FingerprintIsStableAndSensitive) {
  EXPECT_EQ(Fingerprint({{"a", 1}}), Fingerprint({{"a", 1}}));
  EXPECT_NE(Fingerprint({{"a", 1}}), Fingerprint({{"a", 2}}));
  EXPECT_EQ(Fingerprint({{"a", 1}}).size(), 16u);
}

}  // namespace
}  // namespace wami
