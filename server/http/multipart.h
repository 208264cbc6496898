// multipart/form-data (RFC 7578 over RFC 2046) parsed from a whole body in memory: the part names,
// file names, types and byte ranges. No httplib here (its parser needs callbacks the HTTP edge does
// not use, see http_server.cpp); strict and bounded, so that malformed input is a short error.
#pragma once
#include <cstddef>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace clshade::server {

class MultipartError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct FormPart {
  std::string name;          // Content-Disposition: form-data; name="..."
  std::string filename;      // filename="..." (empty when not given)
  std::string content_type;  // the part's Content-Type, lower case ("" when not given)
  std::string_view data;     // a view into the body
};

struct MultipartLimits {
  std::size_t max_parts = 64;
  std::size_t max_header_bytes = 8192;  // all header lines of one part
};

// The boundary parameter of a "multipart/form-data; boundary=..." media type (quoted or not,
// 1..70 characters, RFC 2046); throws MultipartError otherwise.
std::string multipart_boundary(std::string_view content_type);

// Splits `body` into its parts. Rules: an optional preamble, then "--boundary" lines; each part
// has CRLF-terminated header lines, a blank line and its data, which ends at CRLF "--boundary";
// the last delimiter is "--boundary--". Every part needs Content-Disposition: form-data with a
// name; names may not repeat. Throws MultipartError with a short message.
std::vector<FormPart> parse_multipart(std::string_view body, std::string_view boundary,
                                      const MultipartLimits& limits = {});

}  // namespace clshade::server
