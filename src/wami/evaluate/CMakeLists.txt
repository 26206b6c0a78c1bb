wami_module(evaluate SOURCES reconstruction_eval.cc texture_eval.cc detection_eval.cc DEPS wami_reconstruct wami_texture wami_detect wami_raycast TBB::tbb)
