// End-to-end tests: run the `wami` binary as a user would and check exit codes and output.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>
#include <tuple>
#include <algorithm>
#include <cmath>
#include <cstring>

#include "wami/core/file_util.h"
#include "wami/core/testing.h"
#include "wami/io/cameras_io.h"
#include "wami/io/las.h"
#include "wami/io/ply.h"

namespace {

namespace fs = std::filesystem;
using wami::testing::SharedData;
using wami::testing::TempDir;

struct Result {
  int exit_code = -1;
  std::string out, err;
};

// Runs `wami ARGS` with stdout and stderr captured separately.
Result Wami(const std::string& args) {
  TempDir dir;
  const std::string cmd = std::string(WAMI_BINARY) + " " + args + " >" + (dir / "out").string() + " 2>" + (dir / "err").string();
  const int status = std::system(cmd.c_str());
  Result r;
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  r.out = wami::testing::ReadBytes(dir / "out");
  r.err = wami::testing::ReadBytes(dir / "err");
  return r;
}

int Lines(const std::string& s) { return int(std::count(s.begin(), s.end(), '\n')); }

TEST(Cli, HelpListsSubcommandsAndOptionsWithDefaults) {
  const Result top = Wami("--help");
  EXPECT_EQ(top.exit_code, 0);
  EXPECT_NE(top.out.find("info"), std::string::npos) << top.out;
  EXPECT_NE(top.out.find("--config"), std::string::npos);
  const Result info = Wami("info --help");
  EXPECT_EQ(info.exit_code, 0);
  EXPECT_NE(info.out.find("--json"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("--stats"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("(default: off)"), std::string::npos) << "defaults are shown: " << info.out;
  EXPECT_NE(info.out.find("(default: on)"), std::string::npos) << "defaults are shown: " << info.out;
  EXPECT_EQ(Wami("--version").exit_code, 0);
}

TEST(Cli, UsageErrorsExitTwoWithOneLine) {
  for (const char* args : {"--no-such-option", "info --bogus x", "info /no/such/file.las", "frobnicate", ""}) {
    const Result r = Wami(args);
    EXPECT_EQ(r.exit_code, 2) << args << ": " << r.err;
    EXPECT_EQ(Lines(r.err), 1) << args << ": " << r.err;
    EXPECT_TRUE(r.out.empty()) << args;
  }
  EXPECT_NE(Wami("info /no/such/file.las").err.find("/no/such/file.las"), std::string::npos);
}

TEST(Cli, CorruptFilesExitNonZeroWithOneLineNamingTheFile) {
  TempDir dir;
  wami::testing::WriteBytes(dir / "cut.las", "LASF" + std::string(50, '\0'));
  wami::testing::WriteBytes(dir / "bad.ply", "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nend_header\n1\n");
  wami::testing::WriteBytes(dir / "cut.jpg", "\xff\xd8\xff\xe0 not the rest of a jpeg");
  wami::testing::WriteBytes(dir / "bad.tif", "II*\0 nothing");
  wami::testing::WriteBytes(dir / "dataset.json", "{\"schema\": \"wami.dataset\"}");
  for (const char* name : {"cut.las", "bad.ply", "cut.jpg", "bad.tif", "dataset.json"}) {
    const Result r = Wami("info " + (dir / name).string());
    EXPECT_EQ(r.exit_code, 1) << name << ": " << r.err;
    EXPECT_EQ(Lines(r.err), 1) << name << ": " << r.err;
    EXPECT_NE(r.err.find((dir / name).string()), std::string::npos) << r.err;
  }
  // A good file beside a bad one: the good one is still summarised, the exit code reports the bad one.
  wami::PointCloud c;
  c.xyz = {{1, 2, 3}};
  wami::WriteLas(dir / "good.las", c);
  const Result r = Wami("info " + (dir / "good.las").string() + " " + (dir / "cut.las").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.out.find("points: 1"), std::string::npos) << r.out;
}

TEST(Cli, ConfigFileSetsTheSameOptions) {
  TempDir dir;
  wami::PointCloud c;
  c.xyz = {{1, 2, 3}, {4, 5, 6}};
  wami::WriteLas(dir / "c.las", c);
  wami::testing::WriteBytes(dir / "cfg.json", "{\"info\": {\"json\": true, \"stats\": false}}");
  const Result r = Wami("--config " + (dir / "cfg.json").string() + " info " + (dir / "c.las").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["points"], 2);
  EXPECT_FALSE(j.contains("bounds")) << "stats=false from the config file";
  wami::testing::WriteBytes(dir / "bad.json", "{\"info\": {\"nonsense\": 1}}");
  EXPECT_EQ(Wami("--config " + (dir / "bad.json").string() + " info " + (dir / "c.las").string()).exit_code, 2);
  wami::testing::WriteBytes(dir / "broken.json", "{");
  const Result b = Wami("--config " + (dir / "broken.json").string() + " info " + (dir / "c.las").string());
  EXPECT_EQ(b.exit_code, 2);
  EXPECT_EQ(Lines(b.err), 1) << b.err;
}

// Every real file in ../shared/data that wami reads gets a correct summary.
TEST(CliSimulate, WritesADatasetThatInfoReadsAndReportsJson) {
  TempDir dir;
  TempDir out;
  wami::testing::WriteBytes(dir / "sim.json", R"({"orbit": {"frames": 2}, "movers": {"vehicles": 3}})");
  const Result r = Wami("simulate --preset test --config " + (dir / "sim.json").string() + " --seed 4 --out " +
                        out.path().string() + " --threads 2");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto report = nlohmann::json::parse(r.out);
  EXPECT_EQ(report["frames"], 2);
  EXPECT_EQ(report["vehicles"], 3);
  EXPECT_GT(report["render_mpx_per_s"].get<double>(), 0.0);
  EXPECT_TRUE(fs::exists(out / "frames/frame_000001.png"));
  const Result info = Wami("info --json " + out.path().string());
  ASSERT_EQ(info.exit_code, 0) << info.err;
  const auto summary = nlohmann::json::parse(info.out);
  EXPECT_EQ(summary["type"], "wami dataset");
  EXPECT_EQ(summary["crs"]["epsg"], 32617);
  EXPECT_EQ(summary["frames_with_gps_ins"], 2);
  // The options used are kept with the truth, and the command line beat the config file.
  const auto truth = nlohmann::json::parse(wami::testing::ReadBytes(out / "truth/truth.json"));
  EXPECT_EQ(truth["options"]["seed"], 4);
  EXPECT_EQ(truth["options"]["orbit"]["frames"], 2);
}

TEST(CliSimulate, BadOptionsExitTwoNamingTheOption) {
  TempDir dir;
  Result r = Wami("simulate --preset test --orbit.frames -1 --out " + (dir / "o").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("orbit.frames"), std::string::npos) << r.err;
  EXPECT_EQ(Lines(r.err), 1) << r.err;
  wami::testing::WriteBytes(dir / "bad.json", R"({"orbit": {"frame": 2}})");
  r = Wami("simulate --preset test --config " + (dir / "bad.json").string() + " --out " + (dir / "o").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("bad.json: unknown option 'orbit.frame'"), std::string::npos) << r.err;
  wami::testing::WriteBytes(dir / "broken.json", "{orbit");
  r = Wami("simulate --preset test --config " + (dir / "broken.json").string() + " --out " + (dir / "o").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("broken.json"), std::string::npos) << r.err;
  r = Wami("simulate --preset nope --out " + (dir / "o").string());
  EXPECT_EQ(r.exit_code, 2);
  r = Wami("simulate --preset test --sensor.width wide --out " + (dir / "o").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("sensor.width"), std::string::npos) << r.err;
  r = Wami("simulate --preset test");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--out"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "o" / "dataset.json"));
  r = Wami("simulate --preset test --orbit.frames 3 --dump-config");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["orbit"]["frames"], 3);
}

TEST(CliRun, SimulatesWritesTheReportAndResumes) {
  TempDir dir;
  wami::testing::WriteBytes(dir / "sim.json", R"({"orbit": {"frames": 8, "frame_rate_hz": 0.15}})");
  const std::string args = "run --preset test --config " + (dir / "sim.json").string() + " --seed 3 --out " +
                           (dir / "out").string();
  Result r = Wami(args);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto summary = nlohmann::json::parse(r.out);
  EXPECT_EQ(summary["stages"][0]["stage"], "simulate");
  EXPECT_EQ(summary["stages"][0]["status"], "done");
  EXPECT_GT(summary["peak_memory_mb"].get<double>(), 10.0);
  EXPECT_TRUE(fs::exists(dir / "out/report.html"));
  EXPECT_NE(r.err.find("wami run [1/8] simulate"), std::string::npos) << r.err;
  r = Wami(args);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["stages"][0]["status"], "up to date");
}

TEST(CliReconstruct, WritesProductsAndRefusesBadCameraFiles) {
  TempDir sim, out;
  ASSERT_EQ(Wami("simulate --preset test --orbit.frames 8 --orbit.frame_rate_hz 0.15 --sensor.width 320 --sensor.height 240 "
                 "--sensor.focal_px 2600 --movers.vehicles 0 --out " +
                 sim.path().string()).exit_code, 0);
  Result r = Wami("reconstruct " + sim.path().string() + " --cameras " + (sim / "truth/truth.json").string() +
                  " --references 2 --out " + out.path().string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto report = nlohmann::json::parse(r.out);
  EXPECT_GT(report["points"].get<int>(), 1000);
  for (const char* f : {"cloud.las", "cloud.ply", "mesh.ply", "mesh.obj", "dem.tif", "dem_le90.tif", "reconstruct_report.json"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  EXPECT_EQ(wami::ReadLasHeader(out / "cloud.las").point_count, report["points"].get<std::uint64_t>());

  // A broken camera file: one line naming it, exit 1, nothing written.
  TempDir bad;
  wami::testing::WriteBytes(bad / "cams.json", R"({"schema": "wami.cameras", "frames": []})");
  r = Wami("reconstruct " + sim.path().string() + " --cameras " + (bad / "cams.json").string() + " --out " +
           (bad / "o").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("cams.json"), std::string::npos) << r.err;
  EXPECT_EQ(Lines(r.err), 1) << r.err;
  EXPECT_FALSE(fs::exists(bad / "o" / "cloud.las"));
  // A bad option value names the option.
  r = Wami("reconstruct " + sim.path().string() + " --cameras " + (sim / "truth/truth.json").string() +
           " --filter.particles 1 --out " + (bad / "o").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("filter.particles"), std::string::npos) << r.err;
}

// A terrain DEM that is missing, or is no georeferenced raster: a non-zero exit whose last line names
// the file and the fault, before any work, and no cameras written. A bad option value: exit 2 naming it.
TEST(CliCalibrate, BadTerrainDemOrOptionExitsNonZeroNamingIt) {
  TempDir sim, out;
  ASSERT_EQ(Wami("simulate --preset test --orbit.frames 4 --orbit.frame_rate_hz 0.1 --sensor.width 320 --sensor.height 240 "
                 "--sensor.focal_px 2600 --movers.vehicles 0 --out " +
                 sim.path().string()).exit_code, 0);
  auto last_line = [](const std::string& err) {
    const std::string trimmed = err.substr(0, err.find_last_not_of('\n') + 1);
    return trimmed.substr(trimmed.find_last_of('\n') + 1);
  };
  Result r = Wami("calibrate " + sim.path().string() + " --terrain-dem " + (out / "missing.tif").string() + " --out " + (out / "c").string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(last_line(r.err).find("missing.tif"), std::string::npos) << r.err;
  const std::string frame = (sim / "frames/frame_000000.png").string();
  r = Wami("calibrate " + sim.path().string() + " --terrain-dem " + frame + " --out " + (out / "c").string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(last_line(r.err).find("frame_000000.png: the DEM is not georeferenced"), std::string::npos) << r.err;
  for (const auto& [option, field] : {std::pair{"--k2-sigma 0", "k2_sigma"}, {"--k1-sigma -1", "k1_sigma"}, {"--k2-corner-sigma-px 0", "k2_corner_sigma_px"},
                                      {"--max-view-side 10", "max_side"}, {"--focal-prior-sigma-px -1", "focal_prior"}}) {
    r = Wami("calibrate " + sim.path().string() + " " + option + " --out " + (out / "c").string());
    EXPECT_EQ(r.exit_code, 2) << option << ": " << r.err;
    EXPECT_NE(last_line(r.err).find(field), std::string::npos) << option << ": " << r.err;
  }
  // A focal length from a registration folder that holds none.
  r = Wami("calibrate " + sim.path().string() + " --focal-from-registration " + (out / "nowhere").string() + " --out " + (out / "c").string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(last_line(r.err).find("transform.json"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out / "c" / "cameras.json"));
}

TEST(CliTexture, BuildsAddsFramesRendersAndRefusesBadInput) {
  TempDir sim, out, more, views;
  ASSERT_EQ(Wami("simulate --preset test --orbit.frames 6 --orbit.frame_rate_hz 0.15 --sensor.width 320 --sensor.height 240 "
                 "--sensor.focal_px 2600 --out " + sim.path().string()).exit_code, 0);
  const std::string cams = (sim / "truth/truth.json").string();
  // Half the frames first, then the model takes the rest incrementally.
  Result r = Wami("texture " + sim.path().string() + " --cameras " + cams + " --mesh " + (sim / "truth/mesh.ply").string() +
                  " --frame_step 2 --out " + out.path().string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto report = nlohmann::json::parse(r.out);
  EXPECT_EQ(report["frames"].size(), 3u);
  EXPECT_GT(report["texels"].get<double>(), 1e4);
  for (const char* f : {"texture_model.bin", "ortho.tif", "ortho.png", "oblique.png", "texture_report.json"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  r = Wami("texture " + sim.path().string() + " --cameras " + cams + " --model " + (out / "texture_model.bin").string() +
           " --out " + more.path().string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  report = nlohmann::json::parse(r.out);
  ASSERT_EQ(report["frames"].size(), 3u);  // only the frames the model did not hold
  EXPECT_EQ(report["frames"][0]["frame"], 1);
  EXPECT_TRUE(report["frames"][0]["normalised"].get<bool>());
  // By the direction the frames look from: four quarters of the compass hold every frame between them,
  // and a quarter no frame looks from is refused, naming the option's values.
  int in_quarters = 0, refused = 0;
  for (const int azimuth : {0, 90, 180, 270}) {
    TempDir quarter;
    r = Wami("texture " + sim.path().string() + " --cameras " + cams + " --mesh " + (sim / "truth/mesh.ply").string() +
             " --view_azimuth_deg " + std::to_string(azimuth) + " --view_halfwidth_deg 45 --out " + quarter.path().string());
    if (r.exit_code == 0) {
      const std::size_t n = nlohmann::json::parse(r.out)["frames"].size();
      EXPECT_LT(n, 6u) << azimuth;
      in_quarters += int(n);
    } else {
      ++refused;
      EXPECT_NE(r.err.find("no frame looks from within 45 deg of azimuth " + std::to_string(azimuth)), std::string::npos) << r.err;
      EXPECT_FALSE(fs::exists(quarter / "texture_model.bin"));
    }
  }
  EXPECT_GE(in_quarters, 6);
  EXPECT_GE(refused, 1);  // 6 frames 6.7 s apart span well under half the orbit

  r = Wami("render " + more.path().string() + " --cameras " + cams + " --camera 2 --out " + views.path().string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_GT(nlohmann::json::parse(r.out)["covered_fraction"].get<double>(), 0.5);
  for (const char* f : {"frame_2.tif", "frame_2.png", "frame_2_mask.png"}) EXPECT_TRUE(fs::exists(views / f)) << f;
  // A camera file of its own (one camera): --camera FILE.
  {
    auto one = nlohmann::json::parse(wami::testing::ReadBytes(sim / "truth/truth.json"));
    ASSERT_TRUE(one.contains("frames"));
    nlohmann::json keep = nlohmann::json::array();
    for (const auto& f : one["frames"])
      if (f["frame"] == 4) keep.push_back(f);
    one["frames"] = keep;
    wami::testing::WriteBytes(views / "view.json", one.dump());
  }
  r = Wami("render " + more.path().string() + " --camera " + (views / "view.json").string() + " --out " + views.path().string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(fs::exists(views / "frame_4.png"));
  r = Wami("render " + (more / "texture_model.bin").string() + " --ortho --gsd 1 --out " + views.path().string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = Wami("info " + (views / "ortho.tif").string());
  EXPECT_NE(r.out.find("32617"), std::string::npos) << r.out;

  // Bad input: one line naming the file or option, non-zero exit, nothing left behind.
  TempDir bad;
  wami::testing::WriteBytes(bad / "texture_model.bin", "WAMITEX1 but nothing else");
  r = Wami("render " + (bad / "texture_model.bin").string() + " --ortho --out " + (bad / "o").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("texture_model.bin"), std::string::npos) << r.err;
  EXPECT_EQ(Lines(r.err), 1) << r.err;
  EXPECT_FALSE(fs::exists(bad / "o" / "ortho.tif"));
  r = Wami("render " + more.path().string() + " --cameras " + cams + " --camera 99 --out " + (bad / "o").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("frame 99"), std::string::npos) << r.err;
  wami::testing::WriteBytes(bad / "mesh.xyz", "1 2 3\n");
  r = Wami("texture " + sim.path().string() + " --cameras " + cams + " --mesh " + (bad / "mesh.xyz").string() + " --out " +
           (bad / "o").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("mesh.xyz"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(bad / "o" / "texture_model.bin"));
  // A mesh the frames do not see (here at the CRS's origin, thousands of km away): no model of the
  // ground skirt alone.
  wami::testing::WriteBytes(bad / "far.ply",
                            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                            "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n10 0 0\n0 10 0\n3 0 1 2\n");
  r = Wami("texture " + sim.path().string() + " --cameras " + cams + " --mesh " + (bad / "far.ply").string() + " --out " +
           (bad / "o").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("no frame sees the mesh"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(bad / "o" / "texture_model.bin"));
  r = Wami("texture " + sim.path().string() + " --cameras " + cams + " --out " + (bad / "o").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--mesh"), std::string::npos) << r.err;
  r = Wami("texture " + sim.path().string() + " --cameras " + cams + " --mesh " + (sim / "truth/mesh.ply").string() +
           " --sampling.max_incidence_deg 120 --out " + (bad / "o").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("sampling.max_incidence_deg"), std::string::npos) << r.err;
  // A frame's image missing and another's broken: both skipped and listed, the model made of the rest.
  TempDir gaps;
  fs::copy(sim.path(), gaps.path(), fs::copy_options::recursive | fs::copy_options::overwrite_existing);
  fs::remove(gaps / "frames/frame_000003.png");
  wami::testing::WriteBytes(gaps / "frames/frame_000004.png", "not a PNG");
  r = Wami("texture " + gaps.path().string() + " --cameras " + cams + " --mesh " + (sim / "truth/mesh.ply").string() + " --out " +
           (gaps / "tex").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  report = nlohmann::json::parse(r.out);
  EXPECT_EQ(report["frames"].size(), 4u);
  const std::string warnings = report["warnings"].dump();
  EXPECT_NE(warnings.find("frame 3: skipped"), std::string::npos) << warnings;
  EXPECT_NE(warnings.find("frame 4: skipped"), std::string::npos) << warnings;
}

TEST(CliDetect, WritesGeoJsonCsvAndOverlaysAndRefusesBadInput) {
  TempDir sim, tex, out, out2d;
  ASSERT_EQ(Wami("simulate --preset test --orbit.frames 12 --orbit.frame_rate_hz 1 --sensor.width 320 --sensor.height 240 "
                 "--sensor.focal_px 2600 --out " + sim.path().string()).exit_code, 0);
  const std::string cams = (sim / "truth/truth.json").string();
  ASSERT_EQ(Wami("texture " + sim.path().string() + " --cameras " + cams + " --mesh " + (sim / "truth/mesh.ply").string() +
                 " --out " + tex.path().string()).exit_code, 0);
  Result r = Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() +
                  " --overlay_every 4 --depth_pictures true --out " + out.path().string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto summary = nlohmann::json::parse(r.out);
  EXPECT_EQ(summary["method"], "3d");
  EXPECT_EQ(summary["frames_processed"], 12);
  const auto geojson = nlohmann::json::parse(wami::testing::ReadBytes(out / "detections.geojson"));
  EXPECT_EQ(geojson["type"], "FeatureCollection");
  ASSERT_EQ(geojson["features"].size(), summary["detections"].get<std::size_t>());
  if (!geojson["features"].empty()) {
    const auto& f = geojson["features"][0];
    EXPECT_EQ(f["geometry"]["type"], "Point");
    const double lon = f["geometry"]["coordinates"][0], lat = f["geometry"]["coordinates"][1];
    EXPECT_NEAR(lat, 39.98, 0.1);  // the simulator's city near Columbus
    EXPECT_NEAR(lon, -83.0, 0.1);
    for (const char* k : {"frame", "u", "v", "score", "class", "track"}) EXPECT_TRUE(f["properties"].contains(k)) << k;
  }
  // Positions at the targets' centres: the same detections placed where their rays meet the model instead
  // lie the centre height lower and further from the camera.
  {
    TempDir centred, on_ground;
    const std::string every = " --track.enabled false --blobs.threshold 4 --overlay_every 0";  // every blob: some to compare
    ASSERT_EQ(Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() + every + " --out " +
                   centred.path().string()).exit_code, 0);
    ASSERT_EQ(Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() + every +
                   " --vehicle_centre_height_m 0 --dismount_centre_height_m 0 --out " + on_ground.path().string()).exit_code, 0);
    const auto high = nlohmann::json::parse(wami::testing::ReadBytes(centred / "detections.geojson"))["features"];
    const auto low = nlohmann::json::parse(wami::testing::ReadBytes(on_ground / "detections.geojson"))["features"];
    ASSERT_EQ(low.size(), high.size());
    EXPECT_FALSE(low.empty());
    for (std::size_t i = 0; i < low.size(); ++i) {
      const auto& a = high[i]["properties"];
      const auto& b = low[i]["properties"];
      ASSERT_EQ(a["u"], b["u"]);
      EXPECT_NEAR(a["z"].get<double>() - b["z"].get<double>(), a["class"] == "dismount" ? 0.9 : 0.75, 1e-3) << i;
      EXPECT_GT(std::hypot(a["x"].get<double>() - b["x"].get<double>(), a["y"].get<double>() - b["y"].get<double>()), 0.01) << i;
    }
  }
  // Mover tracks: one LineString each, and every reported detection on one of them.
  const auto tracks = nlohmann::json::parse(wami::testing::ReadBytes(out / "tracks.geojson"));
  EXPECT_EQ(tracks["type"], "FeatureCollection");
  EXPECT_EQ(tracks["features"].size(), summary["tracks"].get<std::size_t>());
  std::set<std::int64_t> track_ids;
  for (const auto& t : tracks["features"]) {
    EXPECT_EQ(t["geometry"]["type"], "LineString");
    track_ids.insert(t["properties"]["id"].get<std::int64_t>());
  }
  for (const auto& f : geojson["features"]) EXPECT_EQ(track_ids.count(f["properties"]["track"].get<std::int64_t>()), 1u);
  // Tall structures the model lacks: none, the model being the truth mesh (stacks included).
  const auto structures = nlohmann::json::parse(wami::testing::ReadBytes(out / "structures.geojson"));
  EXPECT_EQ(structures["type"], "FeatureCollection");
  EXPECT_EQ(structures["features"].size(), summary["unmodelled_structures"].get<std::size_t>());
  EXPECT_TRUE(structures["features"].empty());
  const std::string csv = wami::testing::ReadBytes(out / "detections.csv");
  EXPECT_EQ(csv.rfind("frame,u,v,score,class,", 0), 0u);
  EXPECT_EQ(Lines(csv), 1 + int(summary["detections"].get<int>()));
  for (const char* f : {"overlays/frame_0.png", "overlays/depth_0.png", "overlays/frame_4.png", "detect_report.json"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  // A frame saturates (blobs.max_blobs) on its blobs at the threshold, not on the weak ones found below it
  // for the tracker: at a low threshold, with a limit between the two counts, only the frames whose
  // candidates pass it are flagged.
  const std::string low = " --blobs.threshold 4 --track.weak_factor 0.9 --overlay_every 0";
  TempDir all, limited;
  ASSERT_EQ(Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() + low + " --out " +
                 all.path().string()).exit_code, 0);
  ASSERT_EQ(Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() + low +
                 " --blobs.max_blobs 35 --out " + limited.path().string()).exit_code, 0);
  const auto frames_all = nlohmann::json::parse(wami::testing::ReadBytes(all / "detect_report.json"))["frames"];
  const auto frames_limited = nlohmann::json::parse(wami::testing::ReadBytes(limited / "detect_report.json"))["frames"];
  ASSERT_EQ(frames_all.size(), frames_limited.size());
  int saturated = 0, weak_beyond = 0;
  for (std::size_t k = 0; k < frames_all.size(); ++k) {
    const int candidates = frames_all[k]["candidates"], blobs = frames_all[k]["blobs"];
    EXPECT_EQ(frames_limited[k]["saturated"].get<bool>(), candidates > 35) << "frame " << k;
    saturated += candidates > 35;
    weak_beyond += candidates <= 35 && blobs > 35;
  }
  EXPECT_GT(saturated, 0);    // the limit bites on some frames ...
  EXPECT_GT(weak_beyond, 0);  // ... and not on others that hold more than it with their weak blobs
  // Structures known from an earlier run (its structures.geojson) read back; a file that is not one is
  // refused naming it, and nothing is written.
  {
    TempDir again, refused;
    r = Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() + " --structures " +
             (out / "structures.geojson").string() + " --overlay_every 0 --out " + again.path().string());
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(nlohmann::json::parse(r.out)["detections"], summary["detections"]);
    r = Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() + " --structures " +
             (out / "detections.csv").string() + " --overlay_every 0 --out " + (refused / "det").string());
    EXPECT_NE(r.exit_code, 0);
    EXPECT_NE(r.err.find("detections.csv"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(refused / "det"));
  }
  // A structure known where an untracked low-threshold run's first detection lies (its lon, lat and x, y
  // from detections.geojson): the pixels that see its shaft are not searched, counted per frame
  // (structure_px), learning or not; none at radius 0.
  {
    TempDir untracked, known;
    ASSERT_EQ(Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() +
                   " --track.enabled false --blobs.threshold 4 --overlay_every 0 --out " + untracked.path().string()).exit_code, 0);
    const auto found = nlohmann::json::parse(wami::testing::ReadBytes(untracked / "detections.geojson"));
    ASSERT_FALSE(found["features"].empty());
    // Scored against the simulator's movers: each detection's outcome beside the counts.
    {
      TempDir ev;
      const Result scored = Wami("evaluate --detections " + untracked.path().string() + " --truth-movers " +
                                 (sim / "truth/movers.csv").string() + " --out " + ev.path().string());
      ASSERT_EQ(scored.exit_code, 0) << scored.err;
      const auto report = nlohmann::json::parse(wami::testing::ReadBytes(ev / "evaluate_report.json"))["detections"];
      const std::string outcomes = wami::testing::ReadBytes(ev / "detection_outcomes.csv");
      EXPECT_EQ(outcomes.rfind("frame,u,v,score,class,track,outcome,mover,near_tall,on_standing\n", 0), 0u);
      EXPECT_EQ(Lines(outcomes), Lines(wami::testing::ReadBytes(untracked / "detections.csv")));
      int hits = 0, false_alarms = 0;
      for (std::size_t at = 0; (at = outcomes.find(",hit,", at)) != std::string::npos; ++at) ++hits;
      for (std::size_t at = 0; (at = outcomes.find(",false_alarm,", at)) != std::string::npos; ++at) ++false_alarms;
      EXPECT_EQ(false_alarms, report["false_alarms"].get<int>());
      EXPECT_GT(hits, 0);
      EXPECT_GT(false_alarms, 0);  // at threshold 4, untracked
    }
    const auto& first = found["features"][0];
    nlohmann::json point = {{"type", "Feature"},
                            {"geometry", {{"type", "Point"}, {"coordinates", {first["geometry"]["coordinates"][0], first["geometry"]["coordinates"][1]}}}},
                            {"properties", {{"x", first["properties"]["x"]}, {"y", first["properties"]["y"]}, {"features", 3},
                                            {"min_height_m", 20}, {"max_height_m", 60}}}};
    wami::testing::WriteBytes(known / "structures.geojson", nlohmann::json{{"type", "FeatureCollection"}, {"features", {point}}}.dump());
    const auto shaft_px = [&](const std::string& extra) {
      TempDir d;
      const Result run = Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() + " --structures " +
                              (known / "structures.geojson").string() + " --overlay_every 0" + extra + " --out " + d.path().string());
      EXPECT_EQ(run.exit_code, 0) << run.err;
      const auto report = nlohmann::json::parse(wami::testing::ReadBytes(d / "detect_report.json"));
      long n = 0;
      for (const auto& f : report["frames"]) n += f["structure_px"].get<long>();
      return n;
    };
    EXPECT_GT(shaft_px(""), 100);  // 320 (2026-12-24): the shaft stands at the first frame's border
    EXPECT_GT(shaft_px(" --learn true"), 100);
    EXPECT_EQ(shaft_px(" --structure_mask_radius_m 0"), 0);
  }
  // A lower threshold for the blobs classed dismount (per frame, untracked): the same vehicles, and the
  // dismounts at the threshold with more beside them.
  {
    const auto rows = [&](const std::string& extra, const std::string& cls) {
      TempDir d;
      const Result run = Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() +
                              " --track.enabled false --overlay_every 0" + extra + " --out " + d.path().string());
      EXPECT_EQ(run.exit_code, 0) << run.err;
      std::set<std::string> out;
      std::istringstream in(wami::testing::ReadBytes(d / "detections.csv"));
      std::string line;
      std::getline(in, line);
      while (std::getline(in, line))
        if (line.find("," + cls + ",") != std::string::npos) out.insert(line);
      return out;
    };
    const std::set<std::string> vehicles = rows("", "vehicle"), walkers = rows("", "dismount");
    const std::set<std::string> walkers_low = rows(" --blobs.dismount_threshold 6", "dismount");
    EXPECT_EQ(rows(" --blobs.dismount_threshold 6", "vehicle"), vehicles);
    EXPECT_TRUE(std::includes(walkers_low.begin(), walkers_low.end(), walkers.begin(), walkers.end()));
    EXPECT_GT(walkers_low.size(), walkers.size());
    EXPECT_NE(Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() +
                   " --blobs.dismount_threshold -1 --out " + (out / "bad").string()).exit_code, 0);
  }
  // Streaming with a background that keeps learning (what it found changed left out): the same frames.
  TempDir learned;
  r = Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() +
           " --learn true --overlay_every 0 --out " + learned.path().string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["frames_processed"], summary["frames_processed"]);
  // Models learned from different directions: each frame is searched with the one learned most from its
  // own. The two halves of the arc, each textured from its own frames, beside the model of all of them.
  {
    std::vector<double> az;
    const auto tex_report = nlohmann::json::parse(wami::testing::ReadBytes(tex / "texture_report.json"));
    for (const auto& f : tex_report["frames"])
      az.push_back(f["view_azimuth_deg"].get<double>());
    ASSERT_EQ(az.size(), 12u);
    for (double& a : az) a = az[0] + std::remainder(a - az[0], 360.0);  // unwrapped along the arc
    std::sort(az.begin(), az.end());
    TempDir first, second, chosen;
    for (const auto& [dir, lo, hi] : {std::tuple{&first, az[0], az[5]}, std::tuple{&second, az[6], az[11]}}) {
      ASSERT_EQ(Wami("texture " + sim.path().string() + " --cameras " + cams + " --mesh " + (sim / "truth/mesh.ply").string() +
                     " --view_azimuth_deg " + std::to_string((lo + hi) / 2) + " --view_halfwidth_deg " +
                     std::to_string((hi - lo) / 2 + 0.2) + " --out " + dir->path().string()).exit_code, 0);
    }
    r = Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() + " " + first.path().string() +
             " " + second.path().string() + " --models.view_halfwidth_deg 2 --models.min_view_frames 1 --overlay_every 0 --out " +
             chosen.path().string());
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(nlohmann::json::parse(r.out)["frames_per_model"], nlohmann::json::parse("[0, 6, 6]"));
    double last_of_first = -1e9, first_of_second = 1e9;
    const auto chosen_report = nlohmann::json::parse(wami::testing::ReadBytes(chosen / "detect_report.json"));
    for (const auto& f : chosen_report["frames"]) {
      const double a = az[0] + std::remainder(f["view_azimuth_deg"].get<double>() - az[0], 360.0);
      (f["model"] == 1 ? last_of_first : first_of_second) = f["model"] == 1 ? std::max(last_of_first, a) : std::min(first_of_second, a);
    }
    EXPECT_LT(last_of_first, first_of_second);
    // A model of another scene (its origin moved) is refused, naming it.
    std::string bytes = wami::testing::ReadBytes(first / "texture_model.bin");
    std::uint32_t crs_len;
    std::memcpy(&crs_len, &bytes[20], 4);
    const double moved = 1e5;
    std::memcpy(&bytes[24 + crs_len], &moved, 8);
    wami::testing::WriteBytes(first / "texture_model.bin", bytes);
    r = Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + tex.path().string() + " " + first.path().string() +
             " --overlay_every 0 --out " + (chosen / "again").string());
    EXPECT_EQ(r.exit_code, 1);
    EXPECT_NE(r.err.find("texture model 1 (" + (first / "texture_model.bin").string() + ") has another CRS or origin"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(chosen / "again" / "detections.geojson"));
  }
  // View-sector models made in one run (36 sectors of 10 deg: the arc's 17 deg fall in three), found by
  // detect beside the model; with one model in memory at a time, each switch reads the next one again.
  {
    TempDir sectors, chosen;
    r = Wami("texture " + sim.path().string() + " --cameras " + cams + " --mesh " + (sim / "truth/mesh.ply").string() +
             " --view_sectors 36 --out " + sectors.path().string());
    ASSERT_EQ(r.exit_code, 0) << r.err;
    int files = 0;
    const auto texture_report = nlohmann::json::parse(r.out);
    for (const auto& v : texture_report["view_sectors"]) {
      const bool has_frames = v["frames"].get<int>() > 0;
      const std::string file = v["file"];
      EXPECT_EQ(!file.empty(), has_frames) << v.dump();
      if (has_frames) {
        EXPECT_TRUE(fs::exists(sectors / file)) << v.dump();
      }
      EXPECT_NEAR(v["halfwidth_deg"].get<double>(), 10.0, 1e-9);
      files += has_frames;
    }
    EXPECT_GE(files, 2);
    EXPECT_LE(files, 4);
    r = Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + sectors.path().string() +
             " --models.view_halfwidth_deg 3 --models.min_view_frames 1 --models.max_loaded 1 --overlay_every 0 --out " +
             chosen.path().string());
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const auto report = nlohmann::json::parse(wami::testing::ReadBytes(chosen / "detect_report.json"));
    ASSERT_EQ(report["frames_per_model"].size(), std::size_t(1 + files));
    EXPECT_EQ(report["frames_per_model"][0], 0);  // the all-round model is never the most specific
    int switches = 0, previous = -1;
    for (const auto& f : report["frames"]) switches += f["model"].get<int>() != previous, previous = f["model"];
    EXPECT_GE(switches, 2);
    EXPECT_EQ(report["model_loads"], switches);
    // Learning with several models: each frame is learned by the model that searched it.
    r = Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + sectors.path().string() +
             " --models.view_halfwidth_deg 3 --models.min_view_frames 1 --models.max_loaded 1 --learn true --overlay_every 0 --out " +
             (chosen / "learned").string());
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const auto learned = nlohmann::json::parse(r.out);
    EXPECT_EQ(learned["frames_processed"], 12);
    int used = 0, searched = 0;
    for (const auto& n : learned["frames_per_model"]) used += n.get<int>() > 0, searched += n.get<int>();
    EXPECT_GE(used, 2);
    EXPECT_EQ(searched, 12);
    r = Wami("texture " + sim.path().string() + " --cameras " + cams + " --mesh " + (sim / "truth/mesh.ply").string() +
             " --view_sectors 1 --out " + (chosen / "one").string());
    EXPECT_EQ(r.exit_code, 2);
    EXPECT_NE(r.err.find("view_sectors"), std::string::npos) << r.err;
    // Adding frames to a saved model makes no new sector models: refused, nothing written.
    r = Wami("texture " + sim.path().string() + " --cameras " + cams + " --model " + (sectors / "texture_model.bin").string() +
             " --view_sectors 4 --out " + (chosen / "more").string());
    EXPECT_EQ(r.exit_code, 2);
    EXPECT_NE(r.err.find("view_sectors needs --mesh"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(chosen / "more" / "texture_model.bin"));
  }
  // The 2D baseline needs no model.
  r = Wami("detect " + sim.path().string() + " --cameras " + cams + " --method 2d --baseline.history_frames 4 --out " +
           out2d.path().string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["frames_processed"], 8);  // the first 4 fill the history

  TempDir bad;
  r = Wami("detect " + sim.path().string() + " --cameras " + cams + " --out " + (bad / "o").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--model"), std::string::npos) << r.err;
  wami::testing::WriteBytes(bad / "texture_model.bin", "not a model");
  r = Wami("detect " + sim.path().string() + " --cameras " + cams + " --model " + (bad / "texture_model.bin").string() +
           " --out " + (bad / "o").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("texture_model.bin"), std::string::npos) << r.err;
  EXPECT_EQ(Lines(r.err), 1) << r.err;
  EXPECT_FALSE(fs::exists(bad / "o" / "detections.geojson"));
  r = Wami("detect " + sim.path().string() + " --cameras " + cams + " --method 5d --out " + (bad / "o").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("method"), std::string::npos) << r.err;
}

TEST(CliGeoregister, UndoesAPlantedOffsetMovesCamerasAndRefusesBadInput) {
  TempDir sim, out;
  ASSERT_EQ(Wami("simulate --preset test --orbit.frames 3 --out " + sim.path().string()).exit_code, 0);
  // The truth surface moved by a known offset stands in for a model in a drifted metadata frame.
  wami::TriangleMesh mesh = wami::ReadPlyMesh(sim / "truth/mesh_lidar_epoch.ply");
  for (auto& v : mesh.vertices) v += Eigen::Vector3d(14.0, -9.0, 3.0);
  wami::WritePlyMesh(out / "model.ply", mesh);
  Result r = Wami("georegister --model " + (out / "model.ply").string() + " --lidar " + (sim / "reference/lidar.las").string() +
                  " --cameras " + (sim / "truth/truth.json").string() + " --bootstrap 2 --out " + (out / "g").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto report = nlohmann::json::parse(r.out);
  const auto& t = report["georegister_3d"]["transform"];
  EXPECT_NEAR(t["translation_at_pivot"][0].get<double>(), -14.0, 0.15) << t.dump(1);
  EXPECT_NEAR(t["translation_at_pivot"][1].get<double>(), 9.0, 0.15);
  EXPECT_NEAR(t["translation_at_pivot"][2].get<double>(), -3.0, 0.05);
  EXPECT_NEAR(t["scale"].get<double>(), 1.0, 5e-4);
  for (const char* f : {"transform.json", "georegister_report.json", "model_registered.ply", "cameras_registered.json",
                        "grid_reference.tif", "grid_model.tif", "grids.png", "residual.png", "metric_surface.png"})
    EXPECT_TRUE(fs::exists(out / "g" / f)) << f;
  // The registered model lies back on the truth; the cameras moved with it still read as a camera file.
  const wami::TriangleMesh back = wami::ReadPlyMesh(out / "g/model_registered.ply");
  const wami::TriangleMesh truth = wami::ReadPlyMesh(sim / "truth/mesh_lidar_epoch.ply");
  ASSERT_EQ(back.vertices.size(), truth.vertices.size());
  EXPECT_LT((back.vertices[back.vertices.size() / 2] - truth.vertices[truth.vertices.size() / 2]).norm(), 0.3);
  const wami::CameraSet cams = wami::ReadCameraSet(out / "g/cameras_registered.json");
  EXPECT_FALSE(cams.cam_from_world.empty());
  // And for COLMAP and TeleSculptor: one KRTD a frame, and a COLMAP text model, in the same poses.
  std::size_t krtd = 0;
  for (const auto& e : fs::directory_iterator(out / "g/krtd")) krtd += e.path().extension() == ".krtd";
  EXPECT_EQ(krtd, cams.cam_from_world.size());
  const wami::KrtdCamera first = wami::ReadKrtd(fs::directory_iterator(out / "g/krtd")->path());
  EXPECT_NEAR(first.intrinsics.fx(), cams.intrinsics.fx(), 1e-6);
  EXPECT_TRUE(fs::exists(out / "g/colmap/cameras.txt") && fs::exists(out / "g/colmap/images.txt"));
  // Scored against the simulator's truth: the model frame's offset is the planted one, the registration's error small.
  r = Wami("evaluate --model " + (out / "model.ply").string() + " --transform " + (out / "g/transform.json").string() + " --truth-dsm " +
           (sim / "truth/dsm.tif").string() + " --out " + (out / "e").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto scored = nlohmann::json::parse(r.out)["georegistration"];
  EXPECT_NEAR(scored["model_frame_offset_m"][0].get<double>(), -14.0, 0.3) << scored.dump(1);
  EXPECT_NEAR(scored["model_frame_offset_m"][1].get<double>(), 9.0, 0.3);
  EXPECT_LT(scored["horizontal_rms_m"].get<double>(), 0.3);
  EXPECT_LT(scored["vertical_rms_m"].get<double>(), 0.1);
  EXPECT_FALSE(scored.contains("vs_calibrated_frame"));
  // With cameras in the same drifted frame (the true ones at an origin moved by the offset) and their truth,
  // the registration is scored against where those cameras' images put things too.
  auto moved = nlohmann::json::parse(wami::ReadFileText(sim / "truth/truth.json"));
  for (int k = 0; k < 3; ++k) moved["origin"][k] = moved["origin"][k].get<double>() + std::array<double, 3>{14.0, -9.0, 3.0}[k];
  wami::WriteFileAtomic(out / "moved_cameras.json", moved.dump());
  r = Wami("evaluate --model " + (out / "model.ply").string() + " --transform " + (out / "g/transform.json").string() + " --truth-dsm " +
           (sim / "truth/dsm.tif").string() + " --cameras " + (out / "moved_cameras.json").string() + " --truth-cameras " +
           (sim / "truth/truth.json").string() + " --out " + (out / "e2").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto framed = nlohmann::json::parse(r.out)["georegistration"]["vs_calibrated_frame"];
  ASSERT_TRUE(framed.is_object()) << r.out;
  EXPECT_NEAR(framed["frame_offset_m"][0].get<double>(), -14.0, 0.05) << framed.dump(1);
  EXPECT_NEAR(framed["frame_offset_m"][1].get<double>(), 9.0, 0.05);
  EXPECT_NEAR(framed["frame_offset_m"][2].get<double>(), -3.0, 0.05);
  EXPECT_LT(framed["horizontal_rms_m"].get<double>(), 0.3);
  EXPECT_LT(framed["vertical_rms_m"].get<double>(), 0.1);
  EXPECT_LT(framed["model_vs_frame_horizontal_rms_m"].get<double>(), 0.3);
  // The registration the cameras were moved by (georegister_report.json beside the transform): with no
  // ortho, the 3D one, so scored the same.
  ASSERT_TRUE(framed.contains("frame_registration")) << framed.dump(1);
  EXPECT_NEAR(framed["frame_registration"]["horizontal_rms_m"].get<double>(), framed["horizontal_rms_m"].get<double>(), 1e-9);
  EXPECT_EQ(report["frame_registration"]["from"].get<std::string>(), "3d");
  EXPECT_FALSE(report["frame_registration"]["mount_turned"].get<bool>());
  r = Wami("evaluate --model " + (out / "model.ply").string() + " --truth-dsm " + (sim / "truth/dsm.tif").string() + " --out " +
           (out / "bad").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--transform"), std::string::npos) << r.err;

  // Bad input: one line naming the file, non-zero exit, no transform written.
  r = Wami("georegister --model " + (out / "model.ply").string() + " --lidar " + (out / "missing.las").string() + " --out " +
           (out / "bad").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("missing.las"), std::string::npos) << r.err;
  EXPECT_EQ(Lines(r.err), 1) << r.err;
  EXPECT_FALSE(fs::exists(out / "bad" / "transform.json"));
  for (auto& v : mesh.vertices) v += Eigen::Vector3d(5000.0, 0.0, 0.0);  // nowhere near the LIDAR
  wami::WritePlyMesh(out / "far.ply", mesh);
  r = Wami("georegister --model " + (out / "far.ply").string() + " --lidar " + (sim / "reference/lidar.las").string() + " --out " +
           (out / "bad").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("do not overlap"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out / "bad" / "transform.json"));
  r = Wami("georegister --model " + (out / "model.ply").string() + " --out " + (out / "bad").string());
  EXPECT_EQ(r.exit_code, 2);
  r = Wami("georegister --model " + (out / "model.ply").string() + " --lidar " + (sim / "reference/lidar.las").string() +
           " --grid_spacing_m -1 --out " + (out / "bad").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("grid_spacing_m"), std::string::npos) << r.err;
}

TEST(CliEvaluate, LidarToTruthMeshCamerasAndBadInput) {
  TempDir sim, out;
  ASSERT_EQ(Wami("simulate --preset test --orbit.frames 3 --out " + sim.path().string()).exit_code, 0);
  // The LIDAR against the surface it was sampled from: distances are its 0.1 m range noise.
  Result r = Wami("evaluate --mesh " + (sim / "truth/mesh_lidar_epoch.ply").string() + " --lidar " + (sim / "reference/lidar.las").string() +
                  " --cameras " + (sim / "truth/truth.json").string() + " --truth-cameras " + (sim / "truth/truth.json").string() +
                  " --dataset " + sim.path().string() + " --out " + (out / "e").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto report = nlohmann::json::parse(r.out);
  const auto& d = report["lidar_to_mesh"]["distance"];
  EXPECT_GT(report["lidar_to_mesh"]["evaluated"].get<int>(), 10000);
  EXPECT_LT(d["median_m"].get<double>(), 0.1);
  EXPECT_GT(d["median_m"].get<double>(), 0.03);
  EXPECT_LT(report["cameras"]["relative_registration_px"]["max_m"].get<double>(), 1e-6);  // truth against itself
  // The true centres against the simulated GPS fixes: their noise (and bias), metres, not hundreds.
  const auto& gps = report["cameras_vs_gps"];
  EXPECT_EQ(gps["frames"].get<int>(), 3);
  EXPECT_EQ(gps["per_frame"].size(), 3u);
  EXPECT_LT(gps["about_mean_m"]["rmse_m"].get<double>(), 10.0);
  EXPECT_LE(gps["after_similarity_m"]["rmse_m"].get<double>(), gps["about_mean_m"]["rmse_m"].get<double>() + 1e-9);
  for (const char* f : {"evaluate_report.json", "histogram.csv", "histogram.png", "error_map.tif", "error_map.png", "lidar_distances.las"})
    EXPECT_TRUE(fs::exists(out / "e" / f)) << f;
  const std::string csv = wami::testing::ReadBytes(out / "e/histogram.csv");
  EXPECT_EQ(csv.rfind("bin_lo_m,bin_hi_m,count,fraction\n", 0), 0u);
  EXPECT_EQ(Lines(csv), 51);
  const wami::PointCloud pts = wami::ReadLas(out / "e/lidar_distances.las");
  ASSERT_NE(pts.FindScalar("distance"), nullptr);
  EXPECT_EQ(pts.size(), report["lidar_to_mesh"]["evaluated"].get<std::size_t>());

  r = Wami("evaluate --mesh " + (out / "nothing.ply").string() + " --lidar " + (sim / "reference/lidar.las").string() + " --out " +
           (out / "bad").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("nothing.ply"), std::string::npos) << r.err;
  EXPECT_EQ(Lines(r.err), 1) << r.err;
  EXPECT_FALSE(fs::exists(out / "bad" / "evaluate_report.json"));
  r = Wami("evaluate --mesh " + (sim / "truth/mesh.ply").string() + " --out " + (out / "bad").string());
  EXPECT_EQ(r.exit_code, 2);
  r = Wami("evaluate --mesh " + (sim / "truth/mesh.ply").string() + " --lidar " + (sim / "reference/lidar.las").string() +
           " --method guess --out " + (out / "bad").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("method"), std::string::npos) << r.err;
  r = Wami("evaluate --dataset " + sim.path().string() + " --out " + (out / "bad").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--cameras"), std::string::npos) << r.err;
  r = Wami("evaluate --registered-cameras " + (sim / "truth/truth.json").string() + " --mesh " + (sim / "truth/mesh.ply").string() +
           " --lidar " + (sim / "reference/lidar.las").string() + " --out " + (out / "bad").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--registered-cameras"), std::string::npos) << r.err;
  // Depth maps go with a truth mesh; a folder without maps is named.
  r = Wami("evaluate --depth-maps " + out.path().string() + " --out " + (out / "bad").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--truth-mesh"), std::string::npos) << r.err;
  fs::create_directories(out / "nomaps");
  r = Wami("evaluate --depth-maps " + (out / "nomaps").string() + " --truth-mesh " + (sim / "truth/mesh.ply").string() + " --out " +
           (out / "bad").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("nomaps"), std::string::npos) << r.err;
  EXPECT_EQ(Lines(r.err), 1) << r.err;
  EXPECT_FALSE(fs::exists(out / "bad" / "evaluate_report.json"));
}

TEST(CliRun, BadInputExitsNonZeroWithOneLine) {
  TempDir dir;
  Result r = Wami("run --out " + (dir / "o").string());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--preset"), std::string::npos) << r.err;
  r = Wami("run " + (dir / "nowhere").string() + " --out " + (dir / "o").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("nowhere"), std::string::npos) << r.err;
  // Progress lines ("wami run [k/n] ...") and then exactly one error line.
  int error_lines = 0;
  std::istringstream lines(r.err);
  for (std::string line; std::getline(lines, line);)
    if (line.rfind("wami run [", 0) != 0) ++error_lines;
  EXPECT_EQ(error_lines, 1) << r.err;
  EXPECT_FALSE(fs::exists(dir / "o" / "report.html"));
}

TEST(CliImport, Clif2007BecomesADatasetWithItsUnitsChecked) {
  WAMI_REQUIRE_SHARED_DATA("clif2007/pos");
  TempDir dir;
  const Result r = Wami("import --images " + (SharedData() / "clif2007/jpg").string() + " --pos " +
                        (SharedData() / "clif2007/pos").string() + " --out " + (dir / "ds").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto report = nlohmann::json::parse(r.out);
  EXPECT_EQ(report["frames"], 250);
  EXPECT_EQ(report["chosen"]["altitude_unit"], "ft");
  const Result info = Wami("info --json " + (dir / "ds").string());
  ASSERT_EQ(info.exit_code, 0) << info.err;
  EXPECT_EQ(nlohmann::json::parse(info.out)["frames_with_gps_ins"], 250);
}

TEST(CliImport, BadInputExitsNonZeroWithOneLine) {
  TempDir dir;
  Result r = Wami("import --images " + (dir / "none").string() + " --pos " + (dir / "none").string() + " --out " +
                  (dir / "ds").string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(Lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("none"), std::string::npos) << r.err;
  r = Wami("import --images a --pos b --out c --altitude_unit yards");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("altitude_unit"), std::string::npos) << r.err;
}

TEST(CliReal, EveryRealFileIsSummarised) {
  WAMI_REQUIRE_SHARED_DATA("");
  int files = 0;
  for (const auto& e : fs::recursive_directory_iterator(SharedData())) {
    if (!e.is_regular_file()) continue;
    const std::string name = e.path().filename().string();
    const std::string ext = e.path().extension().string();
    if (name == "README.md" || ext == ".conf" || name == "clif_homog.txt" || name == "clif_track_stats.txt") continue;
    // The 250 CLIF frames and POS records: check a sample here; the io tests read every POS record.
    if ((ext == ".jpg" || ext == ".txt" || ext == ".krtd" || ext == ".pos") && e.path().string().find("autzen") == std::string::npos &&
        std::hash<std::string>{}(name) % 10 != 0)
      continue;
    const Result r = Wami("info --json " + e.path().string());
    ASSERT_EQ(r.exit_code, 0) << e.path() << ": " << r.err;
    const auto j = nlohmann::json::parse(r.out);
    EXPECT_EQ(j["file"], e.path().string());
    ++files;
  }
  EXPECT_GE(files, 15);
}

TEST(CliReal, ManyFilesShowProgressOnStderr) {
  WAMI_REQUIRE_SHARED_DATA("clif2007/pos");
  const Result r = Wami("info --no-stats " + (SharedData() / "clif2007/pos").string() + "/*.txt");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("250/250 files"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '(') , 250) << "one summary per file";
}

TEST(CliReal, SummariesHoldTheRightFacts) {
  WAMI_REQUIRE_SHARED_DATA("lidar/autzen_trim.las");
  const fs::path d = SharedData();
  auto info = [&](const std::string& rel) {
    const Result r = Wami("info --json " + (d / rel).string());
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return nlohmann::json::parse(r.out);
  };
  auto las = info("lidar/autzen_trim.las");
  EXPECT_EQ(las["points"], 110000);
  EXPECT_EQ(las["point_format"], 3);
  EXPECT_EQ(las["crs"]["type"], "projected");
  EXPECT_NE(las["crs"]["unit"].get<std::string>().find("foot"), std::string::npos);
  EXPECT_EQ(las["classification"]["2"].get<int>() + las["classification"]["1"].get<int>(), 110000);
  auto las7 = info("lidar/autzen_trim_7.las");
  EXPECT_EQ(las7["version"], "1.4");
  EXPECT_EQ(las7["point_format"], 7);
  EXPECT_EQ(info("lidar/sample_c.las")["points"], 14408);
  EXPECT_EQ(info("lidar/sample_c.las")["classification"]["6"].is_number(), true);
  EXPECT_EQ(info("autzen/autzen-thin.las")["points"], 10653);
  auto ortho = info("autzen/autzen.jpg");
  EXPECT_EQ(ortho["size"][0], 3248);
  EXPECT_EQ(ortho["size"][1], 4385);
  EXPECT_EQ(ortho["pixel_size"][0], 1.0);
  auto wkt = info("autzen/autzen-srs.wkt");
  EXPECT_EQ(wkt["crs_type"], "projected");
  auto frame = info("clif2007/jpg/000000-100006.jpg");
  EXPECT_EQ(frame["size"][0], 668);
  EXPECT_EQ(frame["size"][1], 1004);
  EXPECT_EQ(frame["channels"], 1);
  auto pos = info("clif2007/pos/000000-100006.txt");
  EXPECT_NEAR(pos["altitude_if_feet_m"].get<double>(), 2810.2, 0.1);
  auto krtd = info("clif2007/maptk_reference/ba_output/krtd/000000-100006.krtd");
  EXPECT_NEAR(krtd["fx"].get<double>(), 3582.86, 0.01);
  EXPECT_EQ(info("clif2007/maptk_reference/ba_output/landmarks.ply")["points"], 4280);
}

}  // namespace
