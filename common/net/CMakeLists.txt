add_library(mf_net STATIC frame.c conn.c auth.c handshake.c sendfile.c blob.c)
target_link_libraries(mf_net PUBLIC mf_proto mf_base PkgConfig::LIBUV PRIVATE PkgConfig::CRYPTO)
target_include_directories(mf_net PUBLIC ${CMAKE_SOURCE_DIR}/common)
