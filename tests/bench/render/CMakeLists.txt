matscan_add_benchmark(matscan_render_benchmark
  SOURCES render_benchmark.cc
  LIBS matscan_render)
target_compile_definitions(matscan_render_benchmark PRIVATE MATSCAN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
