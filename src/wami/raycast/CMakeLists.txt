wami_module(raycast SOURCES ray_scene.cc DEPS wami_core Eigen3::Eigen embree TBB::tbb)
wami_test(raycast_test SOURCES ray_scene_test.cc DEPS wami_raycast)
