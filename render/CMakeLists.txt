# The clshade library, one folder and one static library per concern, so each links only the
# third-party code it uses:
#   image/  Frame, outputs, half, EXR (OpenEXR; ZIP chunks by libdeflate), PNG preview (libpng), float TIFF (libtiff), sensor
#           images (colour, depth, labels), frame comparison, texture images decoded (PNG by libpng, JPEG by libjpeg-turbo)
#   mesh/   importers (OBJ, PLY, STL, glTF via tinygltf), generator, the stored mesh format (mesh_file)
#   scene/  the contract's model, its strict JSON reader, projection math, FrameSetup
#   ref/    the CPU reference renderer (raster, shading)
#   scenarios/  scenes built in code: kernel-vs-reference scenarios, benchmark scenes, warm-up
#   cl/     the OpenCL host: options and parameter packing (no OpenCL), then context, programs,
#           buffer arena, commands, passes, readback (opencl.hpp)
# error.h, limits.h, recipe.h and renderer.h (the backend interface) are shared by all of them;
# backend.{h,cpp} picks a renderer by name.

add_library(clshade_image STATIC image/outputs.cpp image/half.cpp image/compare.cpp image/exr.cpp image/exr_zip.cpp image/deflate_writer.cpp
  image/frame_pool.cpp image/preview.cpp image/sensor_images.cpp image/tiff.cpp image/gbuffer.cpp
  image/image_decode.cpp image/texture.cpp)
target_include_directories(clshade_image PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(clshade_image PUBLIC glm::glm PRIVATE OpenEXR::OpenEXR OpenEXR::OpenEXRCore PkgConfig::libdeflate PNG::PNG JPEG::JPEG TIFF::TIFF
  Threads::Threads clshade_warnings)
target_compile_definitions(clshade_image PUBLIC GLM_FORCE_CXX17 GLM_ENABLE_EXPERIMENTAL)
if(libisal_FOUND)
  target_link_libraries(clshade_image PRIVATE PkgConfig::libisal)
  target_compile_definitions(clshade_image PRIVATE CLSHADE_HAVE_ISAL=1)
endif()

add_library(clshade_mesh STATIC mesh/mesh.cpp mesh/obj.cpp mesh/ply.cpp mesh/stl.cpp mesh/gltf.cpp
  mesh/generate.cpp mesh/mesh_file.cpp)
target_include_directories(clshade_mesh PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(clshade_mesh PUBLIC glm::glm clshade_image
  PRIVATE TinyGLTF::TinyGLTF nlohmann_json::nlohmann_json clshade_warnings)
target_compile_definitions(clshade_mesh PUBLIC GLM_FORCE_CXX17 GLM_ENABLE_EXPERIMENTAL)

add_library(clshade_scene STATIC scene/scene.cpp scene/projection.cpp scene/scene_json.cpp
  scene/frame_setup.cpp scene/gltf_scene.cpp)
target_link_libraries(clshade_scene PUBLIC clshade_mesh clshade_image
  PRIVATE nlohmann_json::nlohmann_json clshade_warnings)

add_library(clshade_ref STATIC ref/raster.cpp ref/shade.cpp ref/texture.cpp)

# Relighting (relight.h): request checks and setups per rig over the backend interface.
add_library(clshade_relight STATIC relight.cpp)
target_link_libraries(clshade_relight PUBLIC clshade_scene clshade_batch PRIVATE clshade_warnings)
target_link_libraries(clshade_ref PUBLIC clshade_scene PRIVATE clshade_warnings)

# A batch rendered and encoded as a pipeline (batch_exr.h) over the backend interface.
add_library(clshade_batch STATIC batch_exr.cpp)
target_link_libraries(clshade_batch PUBLIC clshade_scene clshade_image PRIVATE Threads::Threads clshade_warnings)

# The scenario catalogue (scenes built in code) shared by tests/cl, bench/ and the server's warm-up.
add_library(clshade_scenarios STATIC scenarios/scenarios.cpp scenarios/bench_scenes.cpp)
target_link_libraries(clshade_scenarios PUBLIC clshade_scene clshade_image PRIVATE clshade_warnings)

# The OpenCL host in two parts: clshade_cl_host needs no OpenCL (options from the environment,
# parameter packing; unit-tested without a device), clshade_cl drives the device (opencl.hpp).
add_library(clshade_cl_host STATIC cl/cl_options.cpp cl/pack.cpp)
target_link_libraries(clshade_cl_host PUBLIC clshade_scene PRIVATE clshade_warnings)
add_library(clshade_cl STATIC cl/context.cpp cl/buffers.cpp cl/commands.cpp cl/passes.cpp cl/readback.cpp
  cl/cl_renderer.cpp)
target_link_libraries(clshade_cl PUBLIC clshade_cl_host clshade_scene PRIVATE OpenCL::OpenCL Threads::Threads
  clshade_kernels clshade_warnings)
target_compile_definitions(clshade_cl PRIVATE CL_HPP_ENABLE_EXCEPTIONS CL_HPP_TARGET_OPENCL_VERSION=120
  CL_HPP_MINIMUM_OPENCL_VERSION=120 CL_TARGET_OPENCL_VERSION=120)
set(CLSHADE_HAVE_CL ON PARENT_SCOPE)

# Choosing a renderer by name (auto | reference | opencl) for the CLI and the server's workers.
add_library(clshade_backend STATIC backend.cpp)
target_link_libraries(clshade_backend PUBLIC clshade_ref PRIVATE clshade_cl clshade_warnings)
