// Rendering throughput of the simulator: output pixels per second for one demo-preset frame
// (1024 x 768, area sampling and shadows), by samples per pixel and thread count.
//   build/bin/wami_bench_render --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>
#include <tbb/task_arena.h>

#include "wami/raycast/ray_scene.h"
#include "wami/sensor/geodesy.h"
#include "wami/simulate/city.h"
#include "wami/simulate/movers.h"
#include "wami/simulate/platform.h"
#include "wami/simulate/renderer.h"

namespace {

using namespace wami;
using namespace wami::sim;

struct Fixture {
  SimulateOptions options = SimulateOptions::Preset("demo");
  City city = GenerateCity(options.scene, options.seed);
  SceneMesh mesh = BuildStaticMesh(city, Epoch::kImagery);
  RayScene rays{mesh.vertices, mesh.triangles};
  ShadowCasters casters = SelectShadowCasters(mesh, options.light.sun_elevation_deg);
  RayScene caster_rays{casters.vertices, casters.triangles};
  ProjectedCrs crs{options.scene.crs};
  Platform platform = SimulatePlatform(options, crs, Eigen::Vector3d(329000, 4425000, 0),
                                       Eigen::Vector3d(0, 0, city.TerrainHeight(0, 0)), options.seed);
  RayGrid grid{platform.true_camera};
  std::vector<Mover> movers = SimulateMovers(city, options.movers, {0.0}, options.seed);
  SceneMesh mover_mesh;
  std::unique_ptr<RayScene> mover_rays;
  Fixture() {
    for (const Mover& m : movers) AddMoverGeometry(city, m, m.At(0), &mover_mesh);
    mover_rays = std::make_unique<RayScene>(mover_mesh.vertices, mover_mesh.triangles);
  }
};

Fixture& Shared() {
  static Fixture f;
  return f;
}

void BM_RenderFrame(benchmark::State& state) {
  Fixture& f = Shared();
  const int n = int(state.range(0));
  tbb::task_arena arena(int(state.range(1)));
  const bool all_casters = state.range(2) != 0;
  const Renderer renderer(f.city, Layer{&f.mesh, &f.rays}, all_casters ? nullptr : &f.caster_rays);
  const Light light = Light::FromSun(150, 50, 0.22, 6, 200);
  const Footprint footprint(f.mover_mesh, ReachOnTheGround(f.grid, f.platform.frames[0].cam_from_world, light, 2.6));
  const Layer movers{&f.mover_mesh, f.mover_rays.get(), all_casters ? nullptr : &footprint};
  for (auto _ : state) {
    cv::Mat img = renderer.RenderPerspective(f.grid, f.platform.frames[0].cam_from_world, &movers, light, n, 7, arena);
    benchmark::DoNotOptimize(img.data);
  }
  const double px = double(f.grid.camera().width) * f.grid.camera().height;
  state.counters["Mpx/s"] = benchmark::Counter(px * 1e-6, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["triangles"] = double(f.mesh.size());
}
// baseline: 1 = shadow rays against the whole scene and every ray against the movers (the plain method),
// 0 = shadow rays against the shadow casters only, mover rays only near the movers.
BENCHMARK(BM_RenderFrame)->ArgsProduct({{1, 2}, {1, 2}, {0, 1}})->ArgNames({"samples_per_axis", "threads", "baseline"})
    ->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(2.0);

}  // namespace

BENCHMARK_MAIN();
