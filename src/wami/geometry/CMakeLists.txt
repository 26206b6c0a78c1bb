wami_module(geometry SOURCES rigid3.cc DEPS wami_core Eigen3::Eigen)
wami_test(geometry_test SOURCES rigid3_test.cc DEPS wami_geometry)
