add_library(mf_coord STATIC
  coord.c server.c dispatch.c blobs.c intake.c seedpool.c lease.c delta.c delta_stage.c finish.c query.c
  admission.c retention.c sched.c store.c)
target_link_libraries(mf_coord PUBLIC mf_engine mf_image mf_net mf_wire PRIVATE PkgConfig::SQLITE)
target_include_directories(mf_coord PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
add_executable(metrofarm-coordinator main.c)
target_link_libraries(metrofarm-coordinator PRIVATE mf_coord)
