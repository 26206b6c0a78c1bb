wami_module(georegister SOURCES altitude_grid.cc mutual_info.cc align.cc georegister.cc ortho_register.cc georegister_run.cc
            DEPS wami_io wami_sensor TBB::tbb)
wami_test(georegister_test SOURCES georegister_test.cc altitude_grid_test.cc DEPS wami_georegister)
