wami_module(core
  SOURCES error.cc file_util.cc progress.cc logging.cc text.cc
  DEPS spdlog::spdlog)
wami_test(core_test SOURCES file_util_test.cc progress_test.cc text_test.cc DEPS wami_core)
