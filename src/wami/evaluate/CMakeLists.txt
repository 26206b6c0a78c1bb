wami_module(evaluate SOURCES reconstruction_eval.cc texture_eval.cc detection_eval.cc lidar_to_mesh.cc camera_eval.cc dem_eval.cc georegister_eval.cc DEPS wami_calibrate wami_reconstruct wami_texture wami_detect wami_georegister wami_raycast TBB::tbb)
wami_test(evaluate_test SOURCES lidar_to_mesh_test.cc reconstruction_eval_test.cc camera_eval_test.cc detection_eval_test.cc DEPS wami_evaluate)
