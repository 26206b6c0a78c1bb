add_executable(wami_bench_las las_bench.cc)
target_link_libraries(wami_bench_las PRIVATE wami_io benchmark::benchmark)
