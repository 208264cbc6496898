# One GoogleTest binary per unit; every test case is its own CTest entry (gtest_discover_tests).
find_package(GTest REQUIRED)
include(GoogleTest)

# The labels whose tests scripts/test.sh runs again under ASan+UBSan (preset asan; keep this list and
# its `ctest -L` there the same): the target sanitized_tests builds just those tests, not the
# servers, the CLI or http_test, which that stage does not run.
set(CLSHADE_SANITIZED_LABELS unit golden opencl queue)
add_custom_target(sanitized_tests)

# clshade_add_test(<dir>/<name> LIBS ...): tests/<dir>/<name>.cpp (the folder mirrors render/ and
# server/) linked with LIBS, built as the executable <name>.
function(clshade_add_test path)
  cmake_parse_arguments(T "" "" "LIBS;LABELS" ${ARGN})
  get_filename_component(name ${path} NAME)
  add_executable(${name} ${path}.cpp)
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main clshade_warnings)
  target_compile_definitions(${name} PRIVATE CLSHADE_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
    CLSHADE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  if(NOT T_LABELS)
    set(T_LABELS unit)
  endif()
  foreach(label ${T_LABELS})
    if(label IN_LIST CLSHADE_SANITIZED_LABELS)
      add_dependencies(sanitized_tests ${name})
    endif()
  endforeach()
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 120 PROPERTIES LABELS "${T_LABELS}"
    ENVIRONMENT "CLSHADE_TEST_OUT=${CMAKE_BINARY_DIR}/test-out")
endfunction()

clshade_add_test(scene/projection_test LIBS clshade_scene glm::glm)
clshade_add_test(scene/scene_json_test LIBS clshade_scene)
clshade_add_test(scene/relight_test LIBS clshade_relight clshade_ref clshade_scene)
clshade_add_test(scene/gltf_scene_test LIBS clshade_scene clshade_ref)
clshade_add_test(scene/bench_scene_json_test LIBS clshade_scenarios clshade_ref clshade_scene)
clshade_add_test(mesh/mesh_test LIBS clshade_mesh)
clshade_add_test(mesh/mesh_file_test LIBS clshade_mesh)
clshade_add_test(image/exr_test LIBS clshade_image clshade_scene OpenEXR::OpenEXR OpenEXR::OpenEXRUtil)
clshade_add_test(image/exr_zip_test LIBS clshade_image ZLIB::ZLIB)
clshade_add_test(image/frame_pool_test LIBS clshade_image)
clshade_add_test(image/preview_test LIBS clshade_image PNG::PNG)
clshade_add_test(image/texture_test LIBS clshade_image)
clshade_add_test(image/image_decode_test LIBS clshade_image PNG::PNG JPEG::JPEG ZLIB::ZLIB)
clshade_add_test(ref/raster_test LIBS clshade_ref)
clshade_add_test(ref/shade_test LIBS clshade_ref)
clshade_add_test(ref/texture_sampling_test LIBS clshade_ref)
clshade_add_test(ref/golden_test LIBS clshade_ref clshade_image LABELS golden)
clshade_add_test(render/batch_exr_test LIBS clshade_batch clshade_ref clshade_scenarios)
clshade_add_test(cl/pack_test LIBS clshade_cl_host)
clshade_add_test(cl/cl_options_test LIBS clshade_cl_host)
if(CLSHADE_HAVE_CL)
  clshade_add_test(cl/cl_vs_ref_test LIBS clshade_cl clshade_ref clshade_image clshade_scenarios LABELS opencl)
  clshade_add_test(cl/frame_reuse_test LIBS clshade_cl clshade_scenarios LABELS opencl)
  target_link_libraries(batch_exr_test PRIVATE clshade_cl)
  target_compile_definitions(batch_exr_test PRIVATE CLSHADE_HAVE_CL=1)
  clshade_add_test(cl/binary_cache_test LIBS clshade_cl clshade_scenarios LABELS opencl)
  clshade_add_test(scene/intrinsics_render_test LIBS clshade_cl clshade_ref clshade_scene LABELS opencl)
  target_compile_definitions(intrinsics_render_test PRIVATE CLSHADE_HAVE_CL=1)
else()
  clshade_add_test(scene/intrinsics_render_test LIBS clshade_ref clshade_scene)
endif()

# The Redis queue: redis_test needs no server; job_queue_test starts redis-server on loopback
# (label "queue": not "unit", which the image's build stage runs without a Redis).
clshade_add_test(queue/redis_test LIBS clshade_queue)
clshade_add_test(queue/job_queue_test LIBS clshade_queue LABELS queue)

# HTTP API tests: a real clshade-server child process on loopback (server/, client/remote.cpp).
if(TARGET clshade-server)
  clshade_add_test(server/protocol_test LIBS clshade_server)
  clshade_add_test(server/auth_test LIBS clshade_server)
  clshade_add_test(server/queue_config_test LIBS clshade_server)
  pkg_check_modules(HTTPLIB_TEST REQUIRED IMPORTED_TARGET cpp-httplib)
  clshade_add_test(server/drake_protocol_test LIBS clshade_server clshade_ref clshade_image PNG::PNG)
  clshade_add_test(server/http_test LIBS clshade_server clshade_ref clshade_image clshade_mesh PkgConfig::HTTPLIB_TEST
    ZLIB::ZLIB LABELS http)
  if(TARGET http_test)
    add_dependencies(http_test clshade-server clshade)
    target_compile_definitions(http_test PRIVATE CLSHADE_SERVER_EXE="$<TARGET_FILE:clshade-server>"
      CLSHADE_CLI_EXE="$<TARGET_FILE:clshade>")
  endif()
endif()

# Tests of the installed binaries (CLI) live in tests/cli/cli_test.sh.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/cli/cli_test.sh)
  # With the server built, the remote-mode checks run against one on loopback (reference backend).
  set(_cli_server "")
  if(TARGET clshade-server)
    set(_cli_server $<TARGET_FILE:clshade-server>)
  endif()
  add_test(NAME cli_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli/cli_test.sh $<TARGET_FILE:clshade>
    ${PROJECT_SOURCE_DIR} ${_cli_server})
  set_tests_properties(cli_test PROPERTIES LABELS cli)
endif()

# Jobs over Redis across replicas (tests/cluster): redis-server + four clshade-server processes on
# loopback sharing one store; about 30 s. Exit 77 (skipped, with the reason) without redis-server.
if(TARGET clshade-server)
  find_package(Python3 COMPONENTS Interpreter)
  if(Python3_Interpreter_FOUND)
    add_test(NAME cluster_test COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/cluster/cluster_test.py
      $<TARGET_FILE:clshade-server>)
    set_tests_properties(cluster_test PROPERTIES LABELS cluster SKIP_RETURN_CODE 77 TIMEOUT 600)
  endif()
endif()
