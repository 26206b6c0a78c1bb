wami_module(calibrate SOURCES navigation.cc import_clif.cc DEPS wami_io)
wami_test(calibrate_test SOURCES navigation_test.cc import_clif_test.cc DEPS wami_calibrate wami_simulate)
