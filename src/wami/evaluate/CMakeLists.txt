wami_module(evaluate SOURCES reconstruction_eval.cc DEPS wami_reconstruct wami_raycast TBB::tbb)
