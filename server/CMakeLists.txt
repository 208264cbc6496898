# clshade-server: the HTTP service. clshade_server holds the logic (plain structs, worker pool, jobs,
# store); clshade_http is the only library that includes cpp-httplib; main.cpp wires them up.
#   http/    the HTTP edge (httplib) and the route handlers (Api: plain requests in, replies out)
#   worker/  worker processes, their supervisor and the wire protocol between them
#   jobs/    asynchronous batch jobs and their queue
#   store/   the content-addressed store (meshes, G-buffers, job results)
#   drake/   Drake's glTF render-server protocol (POST /render): the form, the scene mapping, the images
#   queue/   jobs over Redis Streams (--queue); clshade_queue is the only library that includes hiredis
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
pkg_check_modules(HIREDIS IMPORTED_TARGET hiredis)
if(NOT HIREDIS_FOUND)
  message(FATAL_ERROR "hiredis not found: run scripts/install-deps.sh (Debian package libhiredis-dev)")
endif()

add_library(clshade_queue STATIC queue/redis.cpp queue/job_queue.cpp)
target_include_directories(clshade_queue PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(clshade_queue PUBLIC nlohmann_json::nlohmann_json Threads::Threads
  PRIVATE PkgConfig::HIREDIS clshade_warnings)

set(OPENAPI_EMBEDDED ${CMAKE_CURRENT_BINARY_DIR}/generated/openapi_embedded.cpp)
add_custom_command(
  OUTPUT ${OPENAPI_EMBEDDED}
  COMMAND ${CMAKE_COMMAND} -DIN=${CMAKE_CURRENT_SOURCE_DIR}/openapi.json -DOUT=${OPENAPI_EMBEDDED}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_file.cmake
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/openapi.json ${CMAKE_CURRENT_SOURCE_DIR}/embed_file.cmake
  COMMENT "Embedding server/openapi.json")

# The server <-> worker protocol alone (typed messages, framing), so fuzz/ can link it without the rest.
add_library(clshade_worker_protocol STATIC worker/protocol.cpp worker/wire.cpp drake/drake_request.cpp)
target_include_directories(clshade_worker_protocol PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(clshade_worker_protocol PUBLIC clshade_image nlohmann_json::nlohmann_json
  PRIVATE clshade_warnings)

add_library(clshade_server STATIC
  config.cpp metrics.cpp
  drake/drake_protocol.cpp
  http/api.cpp http/auth.cpp http/multipart.cpp
  jobs/jobs.cpp jobs/redis_jobs.cpp
  store/sha256.cpp store/store.cpp
  worker/worker.cpp worker/worker_pool.cpp
  ${OPENAPI_EMBEDDED})
target_link_libraries(clshade_server
  PUBLIC clshade_worker_protocol clshade_ref clshade_relight clshade_batch clshade_image clshade_scene clshade_queue nlohmann_json::nlohmann_json Threads::Threads
  PRIVATE clshade_backend clshade_scenarios OpenSSL::Crypto clshade_warnings)
target_compile_definitions(clshade_server PRIVATE CLSHADE_VERSION="${PROJECT_VERSION}")
if(CLSHADE_HAVE_CL)
  target_link_libraries(clshade_server PRIVATE clshade_cl)
  target_compile_definitions(clshade_server PRIVATE CLSHADE_HAVE_CL=1)
endif()

add_library(clshade_http STATIC http/http_server.cpp)
target_link_libraries(clshade_http PUBLIC clshade_server PRIVATE PkgConfig::HTTPLIB clshade_warnings)

add_executable(clshade-server main.cpp)
target_link_libraries(clshade-server PRIVATE clshade_http clshade_server clshade_warnings)
