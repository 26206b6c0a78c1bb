wami_module(core
  SOURCES error.cc file_util.cc progress.cc logging.cc text.cc option_fields.cc robust_fit.cc
  DEPS spdlog::spdlog nlohmann_json::nlohmann_json)
wami_test(core_test SOURCES file_util_test.cc progress_test.cc text_test.cc option_fields_test.cc robust_fit_test.cc DEPS wami_core)
