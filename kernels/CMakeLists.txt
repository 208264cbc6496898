# Embeds every kernels/*.cl into a generated header (kernels_embedded.h) as string literals, so the
# binary carries its kernels; CLSHADE_KERNEL_DIR at run time loads them from disk instead.
file(GLOB CLSHADE_KERNEL_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cl)
set(EMBED_OUT ${CMAKE_CURRENT_BINARY_DIR}/generated/kernels_embedded.h)
add_custom_command(
  OUTPUT ${EMBED_OUT}
  COMMAND ${CMAKE_COMMAND} -DOUT=${EMBED_OUT} "-DFILES=${CLSHADE_KERNEL_FILES}"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed.cmake
  DEPENDS ${CLSHADE_KERNEL_FILES} ${CMAKE_CURRENT_SOURCE_DIR}/embed.cmake
  COMMENT "Embedding OpenCL kernels"
  VERBATIM)
add_custom_target(clshade_kernels_gen DEPENDS ${EMBED_OUT})
add_library(clshade_kernels INTERFACE)
add_dependencies(clshade_kernels clshade_kernels_gen)
target_include_directories(clshade_kernels INTERFACE ${CMAKE_CURRENT_BINARY_DIR}/generated)
