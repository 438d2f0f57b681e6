add_library(mf_engine STATIC caustics.c direct.c engine.c look.c plan.c pool.c report.c stop.c tail.c)
target_link_libraries(mf_engine PUBLIC mf_render mf_stats PRIVATE PkgConfig::JANSSON)
