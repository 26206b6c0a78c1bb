wami_module(pipeline SOURCES run.cc report.cc mesh_view.cc DEPS wami_raycast opencv_imgproc wami_simulate wami_calibrate wami_reconstruct wami_texture wami_detect wami_georegister wami_evaluate wami_io)
target_compile_definitions(wami_pipeline PRIVATE WAMI_VERSION="${PROJECT_VERSION}")
wami_test(pipeline_test SOURCES run_test.cc DEPS wami_pipeline)
