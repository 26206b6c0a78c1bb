// Georegistration stages on the synthetic 1 km^2 town of `wami_eval_georegister --synthetic 1000` (a
// 0.5 m model with walls, 4.9 M points; 2 m LIDAR, 0.25 M points), local metres, 2 cores:
//   build/bin/wami_bench_georegister --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
// Uses only the library's public API, so the same file builds against an older checkout for a
// before/after comparison in one session.
#include <benchmark/benchmark.h>

#include "wami/georegister/altitude_grid.h"
#include "wami/georegister/georegister.h"
#include "wami/georegister/test_town.h"

namespace {

struct Scene {
  wami::PointCloud model, reference;
  std::vector<Eigen::Vector3d> model_top;
  wami::GridSpec spec;
};

const Scene& TheScene() {
  static const Scene scene = [] {
    Scene s;
    const double half = 500;
    const wami::Town town = wami::MakeTown(half, 500, 5);
    s.model = wami::SampleTown(town, half * 0.95, 0.5, 0.15, true, 1, Eigen::Vector3d::Zero());
    s.reference = wami::SampleTown(town, half, 2.0, 0.1, false, 2, Eigen::Vector3d::Zero());
    s.model_top = wami::TopSurface(s.model.xyz, 0.5, 1.0);
    s.model.crs_wkt = s.reference.crs_wkt = "EPSG:32617";
    s.spec = wami::GridSpec::Covering(Eigen::Vector2d(-half, -half), Eigen::Vector2d(half, half), 1.0);
    return s;
  }();
  return scene;
}

void BM_TopSurface(benchmark::State& state) {
  const Scene& s = TheScene();
  for (auto _ : state) benchmark::DoNotOptimize(wami::TopSurface(s.model.xyz, 0.5, 1.0));
  state.counters["points"] = double(s.model.size());
}
BENCHMARK(BM_TopSurface)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_ModelGrid(benchmark::State& state) {
  const Scene& s = TheScene();
  for (auto _ : state) benchmark::DoNotOptimize(wami::BuildAltitudeGrid(s.model_top, s.spec, 3.0));
  state.counters["points"] = double(s.model_top.size());
}
BENCHMARK(BM_ModelGrid)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_ReferenceGrid(benchmark::State& state) {
  const Scene& s = TheScene();
  for (auto _ : state) benchmark::DoNotOptimize(wami::BuildAltitudeGrid(s.reference.xyz, s.spec, 3.0));
}
BENCHMARK(BM_ReferenceGrid)->Unit(benchmark::kMillisecond)->UseRealTime();

// The whole 3D-to-3D registration with its defaults, the model planted 24 m / 2 deg / 0.24 % off.
void BM_Georegister(benchmark::State& state) {
  const Scene& s = TheScene();
  wami::PointCloud moved = s.model;
  const wami::Sim3d planted(1.0024, Eigen::Quaterniond(Eigen::AngleAxisd(2 * M_PI / 180, Eigen::Vector3d::UnitZ())),
                            Eigen::Vector3d(17, -17, 3));
  for (auto& p : moved.xyz) p = planted * p;
  wami::GeoregisterOptions o;
  o.bootstrap = int(state.range(0));
  for (auto _ : state) benchmark::DoNotOptimize(wami::Georegister(o, moved, s.reference));
}
BENCHMARK(BM_Georegister)->Arg(0)->Arg(8)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(3);

}  // namespace

BENCHMARK_MAIN();
