// The CLI's remote mode: `clshade --server URL COMMAND ...` sends commands to a clshade-server.
#pragma once
#include <string>
#include <vector>

namespace clshade {

// args: the command line without the program name and without --server URL, e.g.
// {"render", "scene.json", "-o", "out.exr", "--mesh", "torus=t.ply"}.
// Returns the exit code: 0 ok, 2 bad request (the server's message is printed), 1 other errors.
// api_key: sent as Authorization: Bearer (empty: none, or the password of a URL's user info,
// http://user:KEY@host:port, sent as Basic as it stands). Never printed.
// ca_cert: a PEM file of the CAs an https:// server's certificate must chain to (empty: the
// system's store); the certificate and its host name are always verified.
int remote_main(const std::string& server_url, const std::string& api_key, const std::string& ca_cert,
                const std::vector<std::string>& args);

}  // namespace clshade
