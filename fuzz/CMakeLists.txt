# libFuzzer targets (configure with the "fuzz" preset: clang, ASan+UBSan): one per mesh reader, fuzz_image
# (PNG/JPEG texture decoding), fuzz_scene, and fuzz_worker_reply (request bytes -> the worker's encoded
# reply). .ci/fuzz.sh builds them and runs each for a bounded time.
set(CLSHADE_FUZZ_TARGETS)
foreach(fmt obj ply stl gltf)
  add_executable(fuzz_${fmt} fuzz_${fmt}.cpp)
  target_link_libraries(fuzz_${fmt} PRIVATE clshade_mesh clshade_warnings)
  list(APPEND CLSHADE_FUZZ_TARGETS fuzz_${fmt})
endforeach()
add_executable(fuzz_image fuzz_image.cpp)
target_link_libraries(fuzz_image PRIVATE clshade_image clshade_warnings)
list(APPEND CLSHADE_FUZZ_TARGETS fuzz_image)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_scene.cpp)
  add_executable(fuzz_scene fuzz_scene.cpp)
  target_link_libraries(fuzz_scene PRIVATE clshade_scene clshade_warnings)
  list(APPEND CLSHADE_FUZZ_TARGETS fuzz_scene)
endif()
# Request bytes -> the worker's (error) reply, through the protocol library alone.
add_executable(fuzz_worker_reply fuzz_worker_reply.cpp)
target_link_libraries(fuzz_worker_reply PRIVATE clshade_worker_protocol clshade_scene clshade_mesh clshade_warnings)
list(APPEND CLSHADE_FUZZ_TARGETS fuzz_worker_reply)
foreach(t ${CLSHADE_FUZZ_TARGETS})
  target_link_options(${t} PRIVATE -fsanitize=fuzzer)
endforeach()
# One target that builds every fuzzer: cmake --build build/fuzz --target fuzzers
add_custom_target(fuzzers DEPENDS ${CLSHADE_FUZZ_TARGETS})
