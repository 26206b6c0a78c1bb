# End-to-end tests of the `wami` binary.
wami_test(cli_test SOURCES cli_test.cc DEPS wami_io)
add_dependencies(cli_test wami)
wami_test(report_browser_test SOURCES report_browser_test.cc DEPS wami_core)
add_dependencies(report_browser_test wami)
target_compile_definitions(report_browser_test PRIVATE WAMI_ARTIFACT_DIR="${CMAKE_BINARY_DIR}/artifacts")
