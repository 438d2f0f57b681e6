add_library(mf_net STATIC frame.c conn.c auth.c handshake.c sendfile.c blob.c tls.c delta_codec.c
                           local_film.c)
target_link_libraries(mf_net PUBLIC mf_proto mf_base PkgConfig::LIBUV PRIVATE PkgConfig::SSL PkgConfig::CRYPTO
                                                                       PkgConfig::ZSTD)
target_include_directories(mf_net PUBLIC ${CMAKE_SOURCE_DIR}/common)
# The conversions between messages and the engine's structs: a library of
# their own, so that what needs only the transport (the frame fuzzer, the
# protocol tests) does not link the renderer.
add_library(mf_wire STATIC wire.c)
target_link_libraries(mf_wire PUBLIC mf_net mf_engine)
