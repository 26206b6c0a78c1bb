wami_module(sensor SOURCES camera.cc attitude.cc geodesy.cc stare.cc ray_grid.cc DEPS wami_geometry PROJ::proj)
wami_test(sensor_test SOURCES camera_test.cc attitude_test.cc geodesy_test.cc ray_grid_test.cc DEPS wami_sensor)
