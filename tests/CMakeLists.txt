# One GoogleTest binary per unit; every test case is its own CTest entry (gtest_discover_tests).
find_package(GTest REQUIRED)
include(GoogleTest)

# clshade_add_test(<name> LIBS ...): tests/<name>.cpp linked with LIBS; skipped while the file is absent.
function(clshade_add_test name)
  cmake_parse_arguments(T "" "" "LIBS;LABELS" ${ARGN})
  if(NOT EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${name}.cpp)
    return()
  endif()
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main clshade_warnings)
  target_compile_definitions(${name} PRIVATE CLSHADE_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
    CLSHADE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  if(NOT T_LABELS)
    set(T_LABELS unit)
  endif()
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 120 PROPERTIES LABELS "${T_LABELS}"
    ENVIRONMENT "CLSHADE_TEST_OUT=${CMAKE_BINARY_DIR}/test-out")
endfunction()

clshade_add_test(projection_test LIBS clshade_math glm::glm)
clshade_add_test(scene_json_test LIBS clshade_scene)
clshade_add_test(mesh_test LIBS clshade_mesh)
clshade_add_test(exr_test LIBS clshade_exr clshade_scene OpenEXR::OpenEXR)
clshade_add_test(preview_test LIBS clshade_exr PNG::PNG)
clshade_add_test(ref_raster_test LIBS clshade_ref)
clshade_add_test(ref_shade_test LIBS clshade_ref)
clshade_add_test(golden_test LIBS clshade_ref clshade_exr LABELS golden)
if(CLSHADE_HAVE_CL)
  clshade_add_test(cl_vs_ref_test LIBS clshade_cl clshade_ref clshade_exr LABELS opencl)
endif()

# HTTP API tests: a real clshade-server child process on loopback (server/, client/remote.cpp).
if(TARGET clshade-server)
  pkg_check_modules(HTTPLIB_TEST REQUIRED IMPORTED_TARGET cpp-httplib)
  clshade_add_test(http_test LIBS clshade_server clshade_ref clshade_exr clshade_mesh PkgConfig::HTTPLIB_TEST
    ZLIB::ZLIB LABELS http)
  if(TARGET http_test)
    add_dependencies(http_test clshade-server clshade)
    target_compile_definitions(http_test PRIVATE CLSHADE_SERVER_EXE="$<TARGET_FILE:clshade-server>"
      CLSHADE_CLI_EXE="$<TARGET_FILE:clshade>")
  endif()
endif()

# Tests of the installed binaries (CLI) live in tests/cli_test.sh.
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.sh)
  add_test(NAME cli_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.sh $<TARGET_FILE:clshade>
    ${PROJECT_SOURCE_DIR})
  set_tests_properties(cli_test PROPERTIES LABELS cli)
endif()
