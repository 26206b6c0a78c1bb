wami_module(calibrate SOURCES navigation.cc import_clif.cc ground_features.cc bundle.cc patch_refine.cc calibrate.cc DEPS wami_io opencv_features2d Ceres::ceres TBB::tbb)
wami_test(calibrate_test SOURCES navigation_test.cc import_clif_test.cc ground_features_test.cc bundle_test.cc patch_refine_test.cc DEPS wami_calibrate wami_simulate)
