wami_module(app SOURCES info.cc json_config.cc DEPS wami_io wami_simulate wami_calibrate wami_reconstruct wami_texture wami_detect wami_georegister wami_evaluate wami_pipeline CLI11::CLI11)
add_executable(wami main.cc)
target_link_libraries(wami PRIVATE wami_app glog::glog)  # only to quieten Ceres's log
target_compile_definitions(wami PRIVATE WAMI_VERSION="${PROJECT_VERSION}")
wami_test(app_test SOURCES info_test.cc DEPS wami_app)
