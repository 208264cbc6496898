// The worker process: `clshade-server --worker-fd N`. Reads one request at a time from the socket,
// parses untrusted bytes (meshes, scenes, EXRs), renders, encodes, and answers. Exits on EOF.
#pragma once

namespace clshade::server {

// Serves requests on `fd` until the parent closes it. Returns the process exit status.
int run_worker(int fd);

}  // namespace clshade::server
