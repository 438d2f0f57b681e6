# One cmocka executable per module, registered with a label and a timeout.
add_library(mf_test_support STATIC support/tstat.c support/farmtest.c support/farmproc.c)
target_link_libraries(mf_test_support PUBLIC mf_render mf_image mf_stats mf_engine mf_net mf_coord
  PkgConfig::CMOCKA PkgConfig::JANSSON)
target_include_directories(mf_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/support)
target_compile_definitions(mf_test_support PUBLIC
  MF_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
  MF_SHARED_SCENES_DIR="${CMAKE_SOURCE_DIR}/../shared/scenes")

function(mf_test name dir label timeout)
  add_executable(${name} ${dir}/${name}.c)
  target_link_libraries(${name} PRIVATE mf_test_support)
  add_test(NAME ${name} COMMAND ${name})
  set_tests_properties(${name} PROPERTIES LABELS ${label} TIMEOUT ${timeout})
endfunction()

mf_test(test_error unit unit 30)
mf_test(test_camera unit unit 30)
mf_test(test_v3 unit unit 30)
mf_test(test_film unit unit 60)
mf_test(test_bsdf unit unit 120)
mf_test(test_envmap unit unit 60)
mf_test(test_exr unit unit 30)
mf_test(test_teximage unit unit 30)
mf_test(test_rhat unit unit 60)
mf_test(test_tiles unit unit 60)
mf_test(test_pss unit unit 60)
mf_test(test_mlt integration integration 1200)
mf_test(test_direct integration integration 300)
mf_test(test_chain_state integration integration 120)
target_link_libraries(test_chain_state PRIVATE mf_wire)
mf_test(test_pbrt integration integration 900)
mf_test(test_png unit unit 30)
mf_test(test_proto unit unit 30)
mf_test(test_delta_codec unit unit 60)
target_link_libraries(test_delta_codec PRIVATE PkgConfig::ZSTD)
mf_test(test_blob unit unit 30)
mf_test(test_wire unit unit 30)
target_link_libraries(test_wire PRIVATE mf_wire)
mf_test(test_sched unit unit 30)
mf_test(test_store unit unit 30)
mf_test(test_dispatch unit unit 30)
mf_test(test_stop unit unit 30)
mf_test(test_pool unit unit 30)
mf_test(test_path unit unit 30)
mf_test(test_scene_json unit unit 60)
mf_test(test_cli integration integration 120)
mf_test(test_estimators integration integration 900)
mf_test(test_bdpt_strategies integration integration 900)
mf_test(test_scale_invariance stability stability 900)
mf_test(test_extreme stability stability 1200)
mf_test(test_leave_out integration integration 1200)
mf_test(test_surfaces integration integration 600)
mf_test(test_sds unit unit 60)
mf_test(test_plan unit unit 30)
mf_test(test_caustic integration integration 300)
target_sources(test_caustic PRIVATE support/water.c)
mf_test(test_sobol unit unit 60)
mf_test(test_ply unit unit 30)
mf_test(test_tls unit unit 30)
mf_test(test_local_film unit unit 30)
mf_test(test_env integration integration 600)
mf_test(test_farm integration integration 1500)
target_link_libraries(test_farm PRIVATE mf_cli_core PkgConfig::JANSSON)
set_tests_properties(test_cli PROPERTIES ENVIRONMENT "MF_CLI=$<TARGET_FILE:metrofarm>")
mf_test(test_netns integration integration 600)
target_sources(test_netns PRIVATE support/wiretest.c)
target_link_libraries(test_netns PRIVATE mf_cli_core)
set(MF_FARM_ENV
  "MF_CLI=$<TARGET_FILE:metrofarm>;MF_COORD_BIN=$<TARGET_FILE:metrofarm-coordinator>;MF_WORKER_BIN=$<TARGET_FILE:metrofarm-worker>")
set_tests_properties(test_farm PROPERTIES ENVIRONMENT "${MF_FARM_ENV}")
foreach(t test_adversary test_hostile_coordinator)
  mf_test(${t} integration integration 300)
  target_sources(${t} PRIVATE support/wiretest.c)
  target_link_libraries(${t} PRIVATE mf_cli_core)
  set_tests_properties(${t} PROPERTIES ENVIRONMENT "${MF_FARM_ENV}")
endforeach()
mf_test(test_shutdown integration integration 120)
target_sources(test_shutdown PRIVATE support/wiretest.c)
target_link_libraries(test_shutdown PRIVATE mf_cli_core)
set_tests_properties(test_shutdown PROPERTIES ENVIRONMENT "${MF_FARM_ENV}")
foreach(t test_limits test_lease_limits)
  mf_test(${t} integration integration 300)
  target_sources(${t} PRIVATE support/wiretest.c support/limitstest.c)
  target_link_libraries(${t} PRIVATE mf_cli_core)
  set_tests_properties(${t} PROPERTIES ENVIRONMENT "${MF_FARM_ENV}")
endforeach()
mf_test(test_http integration integration 300)
target_sources(test_http PRIVATE support/httptest.c)
set_tests_properties(test_http PROPERTIES ENVIRONMENT "${MF_FARM_ENV}")
# Headless Chromium against the dashboard; skips (77) where it cannot start.
mf_test(test_dashboard integration integration 600)
target_sources(test_dashboard PRIVATE support/httptest.c)
set_tests_properties(test_dashboard PROPERTIES
  ENVIRONMENT "${MF_FARM_ENV};MF_SCREENSHOT=${CMAKE_BINARY_DIR}/dashboard.png"
  SKIP_RETURN_CODE 77)
mf_test(test_transport integration integration 300)
target_sources(test_transport PRIVATE support/wiretest.c)
target_link_libraries(test_transport PRIVATE mf_cli_core)
set_tests_properties(test_transport PROPERTIES ENVIRONMENT "${MF_FARM_ENV}")
# Namespaces are shared machine state: never alongside the other farm test.
set_tests_properties(test_netns PROPERTIES ENVIRONMENT "${MF_FARM_ENV}" SKIP_RETURN_CODE 77
  RUN_SERIAL TRUE)
mf_test(test_crash integration integration 300)
set_tests_properties(test_crash PROPERTIES ENVIRONMENT "${MF_FARM_ENV}")
# The same file with worker SIGKILLs and a coordinator kill -9 on one job.
add_executable(test_chaos integration/test_crash.c)
target_link_libraries(test_chaos PRIVATE mf_test_support)
target_compile_definitions(test_chaos PRIVATE MF_CHAOS=1)
add_test(NAME test_chaos COMMAND test_chaos)
set_tests_properties(test_chaos PROPERTIES LABELS "integration;chaos" TIMEOUT 180
                     ENVIRONMENT "${MF_FARM_ENV}")
# The soak's short version (bench/bench_soak.c): 12 small jobs from 2
# concurrent clients all end done, and the coordinator's open descriptors
# come back to their idle count (its memory is reported, not checked).
add_test(NAME test_soak COMMAND bench_soak 12 2 --check)
set_tests_properties(test_soak PROPERTIES LABELS "integration" TIMEOUT 300)
mf_test(test_many_workers integration integration 600)
# 48 worker processes take both cores: alone, so that neighbours' 10-s waits hold.
# Label scale: under the sanitizers 48 processes start too slowly for a 12-s
# job to reach them all, so scripts/test.sh leaves it out of that pass (the
# lease code it drives runs there in test_sched and test_farm).
set_tests_properties(test_many_workers PROPERTIES ENVIRONMENT "${MF_FARM_ENV}" RUN_SERIAL TRUE
                     LABELS "integration;scale")

# deploy/ files: YAML parses, objects agree, units verify (Debian's python3).
find_program(MF_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(MF_PYTHON3)
  add_test(NAME test_deploy COMMAND ${MF_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/check_deploy.py
    ${CMAKE_SOURCE_DIR} $<TARGET_FILE:metrofarm-coordinator> $<TARGET_FILE:metrofarm-worker>)
  set_tests_properties(test_deploy PROPERTIES LABELS "unit;deploy" TIMEOUT 60)
  # The man pages and the bash completion against each program's --help.
  add_test(NAME test_man COMMAND ${MF_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/check_man.py
    ${CMAKE_SOURCE_DIR} $<TARGET_FILE:metrofarm> $<TARGET_FILE:metrofarm-coordinator>
    $<TARGET_FILE:metrofarm-worker>)
  set_tests_properties(test_man PROPERTIES LABELS deploy TIMEOUT 60)
endif()
# The Debian package: built, installed with dpkg -i, run, verified, removed.
add_test(NAME test_package COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/deploy/test_package.sh
  ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR})
set_tests_properties(test_package PROPERTIES LABELS deploy TIMEOUT 150 SKIP_RETURN_CODE 77)
# The live Slurm run of deploy/slurm/ (munged, slurmctld, slurmd in their own
# namespaces; refmean gives it the path-traced reference).
add_executable(refmean deploy/refmean.c)
target_link_libraries(refmean PRIVATE mf_test_support)
if(MF_PYTHON3)
  add_test(NAME test_slurm COMMAND ${MF_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/deploy/test_slurm.py
    ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR})
  set_tests_properties(test_slurm PROPERTIES LABELS deploy TIMEOUT 200 SKIP_RETURN_CODE 77
    RUN_SERIAL TRUE)
endif()
