# The generated C lives in the build tree.
find_program(PROTOC_C protoc-c REQUIRED)
set(MF_PROTO_OUT ${CMAKE_CURRENT_BINARY_DIR})
add_custom_command(
  OUTPUT ${MF_PROTO_OUT}/metrofarm.pb-c.c ${MF_PROTO_OUT}/metrofarm.pb-c.h
  COMMAND ${PROTOC_C} --c_out=${MF_PROTO_OUT} -I ${CMAKE_CURRENT_SOURCE_DIR}
          ${CMAKE_CURRENT_SOURCE_DIR}/metrofarm.proto
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/metrofarm.proto
  COMMENT "protoc-c metrofarm.proto")
add_library(mf_proto STATIC ${MF_PROTO_OUT}/metrofarm.pb-c.c)
# Generated code: not ours to warn about.
target_compile_options(mf_proto PRIVATE -w)
target_include_directories(mf_proto SYSTEM PUBLIC ${MF_PROTO_OUT})
target_link_libraries(mf_proto PUBLIC PkgConfig::PROTOBUFC)
