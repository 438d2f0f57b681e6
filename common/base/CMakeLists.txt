add_library(mf_base STATIC array.c clock.c error.c fanout.c heap.c log.c path.c stop_signal.c)
target_include_directories(mf_base PUBLIC ${CMAKE_SOURCE_DIR}/common)
target_link_libraries(mf_base PUBLIC m Threads::Threads)
