add_executable(bench_render bench_render.c)
target_link_libraries(bench_render PRIVATE mf_render)
target_compile_definitions(bench_render PRIVATE MF_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
