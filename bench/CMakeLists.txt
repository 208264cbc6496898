# Benchmarks: programs that print figures (not tests). One executable per bench/<name>.cpp.
add_executable(exr_bench exr_bench.cpp)
target_link_libraries(exr_bench PRIVATE clshade_image PNG::PNG clshade_warnings)
if(CLSHADE_HAVE_CL)  # issue 9's rendered frame (armadillo346k through the OpenCL backend)
  target_link_libraries(exr_bench PRIVATE clshade_cl clshade_scenarios)
  target_compile_definitions(exr_bench PRIVATE CLSHADE_HAVE_CL=1)
endif()

# llvmpipe_bench: the same scenes (render/scenarios/scenarios.h) with Mesa llvmpipe through OSMesa, for the speed bar
# of issue 3 (bench/llvmpipe.md). Built only where Debian's libosmesa6-dev is installed.
pkg_check_modules(OSMesa QUIET IMPORTED_TARGET osmesa)
if(OSMesa_FOUND)
  add_executable(llvmpipe_bench llvmpipe_bench.cpp)
  target_link_libraries(llvmpipe_bench PRIVATE clshade_ref clshade_scenarios PkgConfig::OSMesa clshade_warnings)
else()
  message(STATUS "osmesa not found (libosmesa6-dev): llvmpipe_bench is not built")
endif()

# render_bench: clshade's own backends on the same scenes (median per-phase times, peak RSS, sweeps).
if(CLSHADE_HAVE_CL)
  add_executable(render_bench render_bench.cpp)
  target_link_libraries(render_bench PRIVATE clshade_cl clshade_ref clshade_image clshade_scene clshade_scenarios
    clshade_warnings)
  # relight_bench: a 1080p G-buffer relit vs the same image rendered, in one run (issue 10's goals).
  add_executable(relight_bench relight_bench.cpp)
  target_link_libraries(relight_bench PRIVATE clshade_cl clshade_relight clshade_image clshade_scenarios
    clshade_warnings)
endif()

# auth_bench: the per-request cost of the API-key check (server/http/auth.cpp).
if(TARGET clshade_server)
  add_executable(auth_bench auth_bench.cpp)
  target_link_libraries(auth_bench PRIVATE clshade_server clshade_warnings)
endif()
