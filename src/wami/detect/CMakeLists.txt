wami_module(detect SOURCES change.cc baseline2d.cc track.cc detect.cc DEPS wami_texture opencv_features2d opencv_calib3d opencv_video opencv_imgproc TBB::tbb)
wami_test(detect_test SOURCES detect_test.cc track_test.cc DEPS wami_detect)
