add_library(mf_stats STATIC dist.c rhat.c convergence.c conv_error.c tiles.c)
target_link_libraries(mf_stats PUBLIC mf_base)
