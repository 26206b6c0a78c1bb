wami_module(simulate
  SOURCES sim_options.cc city.cc movers.cc platform.cc renderer.cc simulate.cc
  DEPS wami_io wami_raycast TBB::tbb)
wami_test(simulate_test SOURCES simulate_test.cc DEPS wami_simulate)
