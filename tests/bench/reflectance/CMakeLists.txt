matscan_add_benchmark(matscan_fit_benchmark
  SOURCES fit_benchmark.cc straightforward_fit.cc
  LIBS matscan_reflectance Ceres::ceres)
