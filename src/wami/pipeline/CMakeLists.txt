wami_module(pipeline SOURCES run.cc report.cc DEPS wami_simulate wami_calibrate wami_io)
target_compile_definitions(wami_pipeline PRIVATE WAMI_VERSION="${PROJECT_VERSION}")
wami_test(pipeline_test SOURCES run_test.cc DEPS wami_pipeline)
