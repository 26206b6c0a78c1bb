wami_module(reconstruct SOURCES depth_filter.cc patch_ncc.cc fusion.cc surface.cc reconstruct.cc depth_map_io.cc DEPS wami_io opencv_calib3d TBB::tbb)
wami_test(reconstruct_test SOURCES reconstruct_test.cc patch_ncc_test.cc DEPS wami_reconstruct wami_evaluate wami_simulate)
