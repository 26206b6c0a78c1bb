// LAS read/write throughput on a 10-million-point file (point format 1, 28-byte records), from the page
// cache, with a memcpy of the same bytes as the physical bound measured in the same run.
//   build/bin/wami_bench_las --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <cstring>
#include <filesystem>
#include <random>

#include "wami/core/file_util.h"
#include "wami/io/las.h"

namespace {

constexpr std::size_t kPoints = 10'000'000;

const std::filesystem::path& BenchFile() {
  static const std::filesystem::path path = [] {
    const auto p = std::filesystem::temp_directory_path() / "wami_bench_10M.las";
    wami::PointCloud c;
    c.xyz.resize(kPoints);
    c.intensity.resize(kPoints);
    c.classification.resize(kPoints);
    c.gps_time.resize(kPoints);
    std::mt19937 rng(1);
    std::uniform_real_distribution<double> u(0, 1000);
    for (std::size_t i = 0; i < kPoints; ++i) {
      c.xyz[i] = Eigen::Vector3d(329000 + u(rng), 4429000 + u(rng), 200 + u(rng) * 0.1);
      c.intensity[i] = std::uint16_t(i);
      c.classification[i] = std::uint8_t(i % 7);
      c.gps_time[i] = double(i) * 1e-5;
    }
    c.crs_wkt = "EPSG:32617";
    wami::LasWriteOptions o;
    o.version_minor = 2;
    o.point_format = 1;
    wami::WriteLas(p, c, o);
    return p;
  }();
  return path;
}

void BM_LasRead(benchmark::State& state) {
  const auto& path = BenchFile();
  wami::LasReadOptions o;
  o.xyz_only = state.range(0) == 0;
  wami::ReadLas(path, o);  // warm the page cache
  for (auto _ : state) {
    wami::PointCloud c = wami::ReadLas(path, o);
    benchmark::DoNotOptimize(c.xyz.data());
  }
  state.SetItemsProcessed(state.iterations() * kPoints);
  state.SetBytesProcessed(state.iterations() * std::int64_t(wami::RegularFileSize(path)));
  state.SetLabel(o.xyz_only ? "xyz only" : "all attributes");
}
BENCHMARK(BM_LasRead)->Arg(1)->Arg(0)->Unit(benchmark::kMillisecond)->UseRealTime();

// Reading tile after tile into one cloud: the memory is reused, so no page faults on new memory.
void BM_LasReadReused(benchmark::State& state) {
  const auto& path = BenchFile();
  wami::LasReadOptions o;
  o.xyz_only = state.range(0) == 0;
  wami::PointCloud c;
  wami::ReadLasInto(path, &c, o);
  for (auto _ : state) {
    wami::ReadLasInto(path, &c, o);
    benchmark::DoNotOptimize(c.xyz.data());
  }
  state.SetItemsProcessed(state.iterations() * kPoints);
  state.SetBytesProcessed(state.iterations() * std::int64_t(wami::RegularFileSize(path)));
  state.SetLabel(o.xyz_only ? "xyz only, reused cloud" : "all attributes, reused cloud");
}
BENCHMARK(BM_LasReadReused)->Arg(1)->Arg(0)->Unit(benchmark::kMillisecond)->UseRealTime();

// What fresh memory costs on this machine: first touch of as many bytes as a read of all attributes
// allocates (xyz 24 + intensity 2 + class, returns 3 + source id 2 + gps time 8 = 39 bytes a point).
void BM_FreshMemoryBound(benchmark::State& state) {
  for (auto _ : state) {
    std::vector<char> v(kPoints * 39);
    benchmark::DoNotOptimize(v.data());
  }
  state.SetItemsProcessed(state.iterations() * kPoints);
}
BENCHMARK(BM_FreshMemoryBound)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_LasWrite(benchmark::State& state) {
  const wami::PointCloud c = wami::ReadLas(BenchFile());
  const auto out = std::filesystem::temp_directory_path() / "wami_bench_write.las";
  wami::LasWriteOptions o;
  o.version_minor = 2;
  o.point_format = 1;
  for (auto _ : state) wami::WriteLas(out, c, o);
  state.SetItemsProcessed(state.iterations() * kPoints);
  state.SetBytesProcessed(state.iterations() * std::int64_t(wami::RegularFileSize(out)));
  std::filesystem::remove(out);
}
BENCHMARK(BM_LasWrite)->Unit(benchmark::kMillisecond)->UseRealTime();

// The bound: one thread copying the same number of bytes between two warm buffers.
void BM_MemcpyBound(benchmark::State& state) {
  const std::size_t bytes = kPoints * 28;
  std::vector<char> a(bytes, 1), b(bytes, 0);
  for (auto _ : state) {
    std::memcpy(b.data(), a.data(), bytes);
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * kPoints);
  state.SetBytesProcessed(state.iterations() * std::int64_t(bytes));
}
BENCHMARK(BM_MemcpyBound)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
