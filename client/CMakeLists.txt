# clshade: the CLI (render, preview, gen; remote mode talks to clshade-server).
add_executable(clshade main.cpp)
target_link_libraries(clshade PRIVATE clshade_ref clshade_exr clshade_scene clshade_warnings Threads::Threads)
if(CLSHADE_HAVE_CL)
  target_link_libraries(clshade PRIVATE clshade_cl)
  target_compile_definitions(clshade PRIVATE CLSHADE_HAVE_CL=1)
endif()
