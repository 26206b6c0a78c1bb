add_executable(wami_bench_las las_bench.cc)
target_link_libraries(wami_bench_las PRIVATE wami_io benchmark::benchmark)
add_executable(wami_bench_render render_bench.cc)
target_link_libraries(wami_bench_render PRIVATE wami_simulate benchmark::benchmark)
