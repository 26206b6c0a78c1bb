wami_module(geometry SOURCES rigid3.cc point_sets.cc DEPS wami_core Eigen3::Eigen)
wami_test(geometry_test SOURCES rigid3_test.cc point_sets_test.cc DEPS wami_geometry)
