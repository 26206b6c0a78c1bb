// Rendering throughput of the textured model (expected grey + spread + range, optionally normals):
// output megapixels per second for one camera view and for a true ortho, by thread count.
//   build/bin/wami_bench_texture TEXTURE_DIR CAMERAS FRAME --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
// TEXTURE_DIR holds texture_model.bin (`wami texture`); CAMERAS is a wami.cameras file with FRAME in it.
#include <benchmark/benchmark.h>
#include <tbb/task_arena.h>

#include <cstdio>
#include <cstdlib>
#include <memory>

#include "wami/texture/texture.h"

namespace {

using namespace wami;

struct Fixture {
  TexturedModel textured;
  std::unique_ptr<RayGrid> rays;
  Rigid3d pose;
};
Fixture* g_fixture = nullptr;

void BM_RenderCamera(benchmark::State& state) {
  Fixture& f = *g_fixture;
  tbb::task_arena arena(int(state.range(0)));
  const RenderLayers layers{state.range(3) != 0, state.range(1) != 0, state.range(2) != 0};
  for (auto _ : state) {
    RenderedView v = RenderPerspective(*f.textured.scene, f.textured.surface(), *f.rays, f.pose, layers, arena);
    benchmark::DoNotOptimize(v.expected.data);
  }
  const Camera& c = f.rays->camera();
  state.counters["Mpx/s"] = benchmark::Counter(double(c.width) * c.height * 1e-6, benchmark::Counter::kIsIterationInvariantRate);
}
// quantiles 1 is what `wami detect` renders (q05/q95 beside the median and spread); texture 0 traces the
// geometry alone (range and mask), which separates the texel lookups' cost from the ray tracing's.
BENCHMARK(BM_RenderCamera)->ArgNames({"threads", "normals", "quantiles", "texture"})->Args({1, 0, 0, 1})->Args({2, 0, 0, 1})->Args({2, 1, 0, 1})->Args({2, 0, 1, 1})->Args({2, 0, 0, 0})->Args({1, 0, 0, 0})->UseRealTime()->Unit(benchmark::kMillisecond);

void BM_RenderOrtho(benchmark::State& state) {
  Fixture& f = *g_fixture;
  tbb::task_arena arena(int(state.range(0)));
  const OrthoGrid grid = OrthoGridOver(*f.textured.model, 0.5);
  for (auto _ : state) {
    RenderedView v = RenderOrtho(*f.textured.scene, f.textured.surface(), grid, {true, false}, arena);
    benchmark::DoNotOptimize(v.expected.data);
  }
  state.counters["Mpx/s"] = benchmark::Counter(double(grid.width) * grid.height * 1e-6, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(BM_RenderOrtho)->ArgNames({"threads"})->Arg(1)->Arg(2)->UseRealTime()->Unit(benchmark::kMillisecond);

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (argc != 4) {
    std::fprintf(stderr, "usage: wami_bench_texture TEXTURE_DIR CAMERAS FRAME [benchmark flags]\n");
    return 2;
  }
  try {
    Fixture f;
    f.textured = LoadTexturedModel(std::filesystem::path(argv[1]) / "texture_model.bin");
    const CameraSet cams = ReadCameraSet(argv[2]);
    f.pose = cams.InWorldAt(cams.cam_from_world.at(std::atoll(argv[3])), f.textured.model->origin);
    f.rays = std::make_unique<RayGrid>(cams.intrinsics);
    g_fixture = &f;
    benchmark::RunSpecifiedBenchmarks();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "wami_bench_texture: %s\n", e.what());
    return 1;
  }
  return 0;
}
