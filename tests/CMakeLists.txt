# End-to-end tests of the `wami` binary.
wami_test(cli_test SOURCES cli_test.cc DEPS wami_io)
add_dependencies(cli_test wami)
