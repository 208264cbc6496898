# The clshade library, split by concern so each target links only the third-party code it uses:
# math (projection), mesh (importers), scene (JSON contract), exr (OpenEXR + PNG preview),
# ref (CPU reference), cl (OpenCL pipeline), and clshade_render tying them together.

add_library(clshade_math STATIC projection.cpp scene.cpp half.cpp)
target_include_directories(clshade_math PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(clshade_math PUBLIC glm::glm PRIVATE clshade_warnings)
target_compile_definitions(clshade_math PUBLIC GLM_FORCE_CXX17 GLM_ENABLE_EXPERIMENTAL)

add_library(clshade_mesh STATIC mesh.cpp mesh_obj.cpp mesh_ply.cpp mesh_stl.cpp mesh_gltf.cpp mesh_gen.cpp)
target_link_libraries(clshade_mesh PUBLIC clshade_math
  PRIVATE TinyGLTF::TinyGLTF nlohmann_json::nlohmann_json clshade_warnings)

add_library(clshade_scene STATIC scene_json.cpp frame.cpp frame_compare.cpp)
target_link_libraries(clshade_scene PUBLIC clshade_mesh PRIVATE nlohmann_json::nlohmann_json clshade_warnings)

add_library(clshade_exr STATIC exr_io.cpp preview.cpp)
target_link_libraries(clshade_exr PUBLIC clshade_math PRIVATE OpenEXR::OpenEXR PNG::PNG clshade_warnings)

add_library(clshade_ref STATIC ref_renderer.cpp ref_shade.cpp)
target_link_libraries(clshade_ref PUBLIC clshade_scene PRIVATE clshade_warnings)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/cl_renderer.cpp)
  file(GLOB CLSHADE_CL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cl_*.cpp)
  add_library(clshade_cl STATIC ${CLSHADE_CL_SOURCES})
  target_link_libraries(clshade_cl PUBLIC clshade_scene PRIVATE OpenCL::OpenCL Threads::Threads clshade_kernels
    clshade_warnings)
  target_compile_definitions(clshade_cl PRIVATE CL_HPP_ENABLE_EXCEPTIONS CL_HPP_TARGET_OPENCL_VERSION=120
    CL_HPP_MINIMUM_OPENCL_VERSION=120 CL_TARGET_OPENCL_VERSION=120)
  set(CLSHADE_HAVE_CL ON PARENT_SCOPE)
endif()
