wami_module(detect SOURCES change.cc baseline2d.cc track.cc detect.cc DEPS wami_texture opencv_features2d opencv_calib3d opencv_video opencv_imgproc TBB::tbb)
wami_test(detect_test SOURCES detect_test.cc track_test.cc DEPS wami_detect)
# The per-pixel loops of change.cc vectorise only when float compares may not trap (no FP exceptions are used).
set_source_files_properties(change.cc PROPERTIES COMPILE_OPTIONS -fno-trapping-math)
