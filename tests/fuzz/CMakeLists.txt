# libFuzzer targets (clang with -DMF_FUZZ=ON; scripts/fuzz.sh builds and
# runs them). The libraries are compiled with fuzzer-no-link coverage and
# ASan + UBSan by the top-level CMakeLists.txt; each target adds libFuzzer's
# main. The scene targets link mesh_stub.c in place of render/mesh_import.c,
# so a fuzzed scene never reads a mesh file.
function(mf_fuzz name)
  add_executable(${name} ${name}.c ${ARGN})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  add_dependencies(fuzz ${name})
endfunction()

add_custom_target(fuzz)
mf_fuzz(fuzz_frame)
target_link_libraries(fuzz_frame PRIVATE mf_net)
mf_fuzz(fuzz_delta)
target_link_libraries(fuzz_delta PRIVATE mf_net mf_coord)
# One source for both scene targets (MF_FUZZ_JSON picks the loader).
add_executable(fuzz_scene_json fuzz_scene_pbrt.c mesh_stub.c)
target_compile_definitions(fuzz_scene_json PRIVATE MF_FUZZ_JSON)
target_link_options(fuzz_scene_json PRIVATE -fsanitize=fuzzer)
add_dependencies(fuzz fuzz_scene_json)
target_link_libraries(fuzz_scene_json PRIVATE mf_render)
mf_fuzz(fuzz_scene_pbrt mesh_stub.c)
target_link_libraries(fuzz_scene_pbrt PRIVATE mf_render)
mf_fuzz(fuzz_exr)
target_link_libraries(fuzz_exr PRIVATE mf_image)
mf_fuzz(fuzz_teximage)
target_link_libraries(fuzz_teximage PRIVATE mf_image)
# The daemons' frame handling in process, on detached connections
# (net/conn.h): the coordinator's dispatch and the worker's session.
mf_fuzz(fuzz_coord_dispatch)
target_link_libraries(fuzz_coord_dispatch PRIVATE mf_coord)
mf_fuzz(fuzz_worker_frames)
target_link_libraries(fuzz_worker_frames PRIVATE mf_worker)

# Writes the binary seeds of tests/fuzz/corpus from real messages and
# images (once, by hand: the seeds are committed).
add_executable(fuzz_seeds seeds.c seeds_daemons.c)
target_link_libraries(fuzz_seeds PRIVATE mf_net mf_image)
