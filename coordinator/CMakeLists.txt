# The dashboard's files (coordinator/web/) become a C table at build time
# (http_web.c in the build tree): the binary serves them without a file
# on disk, and nothing is fetched from elsewhere.
set(MF_WEB_FILES index.html app.js style.css)
set(MF_WEB_DEPS)
foreach(f ${MF_WEB_FILES})
  list(APPEND MF_WEB_DEPS ${CMAKE_CURRENT_SOURCE_DIR}/web/${f})
endforeach()
string(REPLACE ";" "," MF_WEB_LIST "${MF_WEB_FILES}")
add_custom_command(OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/http_web.c
  COMMAND ${CMAKE_COMMAND} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/http_web.c
    -DDIR=${CMAKE_CURRENT_SOURCE_DIR}/web -DFILES=${MF_WEB_LIST}
    -P ${CMAKE_CURRENT_SOURCE_DIR}/web/embed.cmake
  DEPENDS ${MF_WEB_DEPS} ${CMAKE_CURRENT_SOURCE_DIR}/web/embed.cmake VERBATIM)

add_library(mf_coord STATIC
  coord.c server.c dispatch.c blobs.c intake.c seedpool.c lease.c handback.c delta.c delta_stage.c merge.c finish.c query.c
  admission.c retention.c sched.c store.c record.c checkpoint.c http.c http_events.c http_snapshot.c http_metrics.c
  ${CMAKE_CURRENT_BINARY_DIR}/http_web.c)
target_link_libraries(mf_coord PUBLIC mf_engine mf_image mf_net mf_wire
  PRIVATE PkgConfig::SQLITE PkgConfig::MHD PkgConfig::JANSSON)
target_include_directories(mf_coord PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
add_executable(metrofarm-coordinator main.c)
target_link_libraries(metrofarm-coordinator PRIVATE mf_coord)
