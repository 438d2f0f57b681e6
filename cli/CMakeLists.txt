add_library(mf_cli_core STATIC render_cmd.c farm_cmd.c farm_local.c status_view.c client.c compare_cmd.c)
target_link_libraries(mf_cli_core PUBLIC mf_render mf_image mf_engine mf_coord mf_worker mf_net mf_wire
  PRIVATE PkgConfig::JANSSON)
add_executable(metrofarm main.c)
target_link_libraries(metrofarm PRIVATE mf_cli_core)
