// multipart/form-data splitting (multipart.h). Works on the whole body: finds each delimiter with
// std::string_view::find, so the cost is linear in the body, and every error names what is wrong.
#include "server/http/multipart.h"

#include <algorithm>
#include <cctype>

namespace clshade::server {
namespace {

std::string lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

bool boundary_char(char c) {  // RFC 2046 bchars
  return std::isalnum(static_cast<unsigned char>(c)) || std::string_view("'()+_,-./:=? ").find(c) != std::string_view::npos;
}

// The value of parameter `key` in "form-data; name=\"scene\"; filename=\"a.gltf\"" (quoted-string or
// token); `found` says whether it was there.
std::string param(std::string_view header, std::string_view key, bool* found) {
  *found = false;
  std::size_t i = header.find(';');
  while (i != std::string_view::npos && i < header.size()) {
    std::size_t j = i + 1;
    while (j < header.size() && (header[j] == ' ' || header[j] == '\t')) ++j;
    const std::size_t eq = header.find('=', j);
    if (eq == std::string_view::npos) return "";
    const std::string k = lower(trim(header.substr(j, eq - j)));
    std::size_t v = eq + 1;
    std::string value;
    if (v < header.size() && header[v] == '"') {
      ++v;
      while (v < header.size() && header[v] != '"') {
        if (header[v] == '\\' && v + 1 < header.size()) ++v;
        value += header[v++];
      }
      if (v >= header.size()) throw MultipartError("unterminated quoted parameter in a part header");
      ++v;
    } else {
      const std::size_t end = std::min(header.find(';', v), header.size());
      value = std::string(trim(header.substr(v, end - v)));
      v = end;
    }
    if (k == key) {
      *found = true;
      return value;
    }
    i = header.find(';', v);
  }
  return "";
}

}  // namespace

std::string multipart_boundary(std::string_view content_type) {
  const std::size_t semi = content_type.find(';');
  if (lower(trim(content_type.substr(0, semi))) != "multipart/form-data")
    throw MultipartError("the body must be multipart/form-data");
  bool found = false;
  const std::string b = param(content_type, "boundary", &found);
  if (!found || b.empty() || b.size() > 70 || b.back() == ' ' || !std::all_of(b.begin(), b.end(), boundary_char))
    throw MultipartError("the multipart/form-data Content-Type has no valid boundary");
  return b;
}

std::vector<FormPart> parse_multipart(std::string_view body, std::string_view boundary,
                                      const MultipartLimits& limits) {
  const std::string dash = "--" + std::string(boundary);
  const std::string delim = "\r\n" + dash;
  // The first delimiter: at the start, or after a preamble ending in CRLF.
  std::size_t pos;
  if (body.substr(0, dash.size()) == dash) {
    pos = dash.size();
  } else {
    const std::size_t d = body.find(delim);
    if (d == std::string_view::npos) throw MultipartError("malformed multipart body: no boundary delimiter");
    pos = d + delim.size();
  }
  std::vector<FormPart> parts;
  for (;;) {
    // After a delimiter: "--" ends the body, else optional whitespace and CRLF start a part.
    if (body.substr(pos, 2) == "--") return parts;  // the close delimiter (an epilogue may follow)
    while (pos < body.size() && (body[pos] == ' ' || body[pos] == '\t')) ++pos;
    if (body.substr(pos, 2) != "\r\n") throw MultipartError("malformed multipart body: a delimiter is not followed by CRLF");
    pos += 2;
    if (parts.size() >= limits.max_parts)
      throw MultipartError("more than " + std::to_string(limits.max_parts) + " parts in the form");
    const std::size_t head_end = body.find("\r\n\r\n", pos);
    const bool no_headers = body.substr(pos, 2) == "\r\n";
    if (!no_headers && (head_end == std::string_view::npos || head_end - pos > limits.max_header_bytes))
      throw MultipartError("malformed multipart body: part headers not terminated within " +
                           std::to_string(limits.max_header_bytes) + " bytes");
    FormPart part;
    bool disposition = false;
    const std::string_view headers = no_headers ? std::string_view() : body.substr(pos, head_end - pos);
    if (headers.find(delim) != std::string_view::npos) throw MultipartError("malformed multipart body: a part has no blank line after its headers");
    for (std::size_t line_start = 0; line_start < headers.size();) {
      std::size_t line_end = headers.find("\r\n", line_start);
      if (line_end == std::string_view::npos) line_end = headers.size();
      const std::string_view line = headers.substr(line_start, line_end - line_start);
      line_start = line_end + 2;
      const std::size_t colon = line.find(':');
      if (colon == std::string_view::npos || colon == 0) throw MultipartError("malformed part header line");
      const std::string key = lower(trim(line.substr(0, colon)));
      const std::string_view value = trim(line.substr(colon + 1));
      if (key == "content-disposition") {
        if (lower(trim(value.substr(0, value.find(';')))) != "form-data")
          throw MultipartError("a part's Content-Disposition is not form-data");
        bool has_name = false, has_file = false;
        part.name = param(value, "name", &has_name);
        part.filename = param(value, "filename", &has_file);
        if (!has_name || part.name.empty()) throw MultipartError("a part has no name");
        disposition = true;
      } else if (key == "content-type") {
        part.content_type = lower(trim(value.substr(0, value.find(';'))));
      }  // other headers (Content-Transfer-Encoding is deprecated by RFC 7578) are ignored
    }
    if (!disposition) throw MultipartError("a part has no Content-Disposition header");
    const std::size_t data_start = no_headers ? pos + 2 : head_end + 4;
    const std::size_t data_end = body.find(delim, data_start);
    if (data_end == std::string_view::npos)
      throw MultipartError("malformed multipart body: part \"" + part.name.substr(0, 64) + "\" is not terminated");
    part.data = body.substr(data_start, data_end - data_start);
    for (const FormPart& p : parts)
      if (p.name == part.name) throw MultipartError("form field \"" + part.name.substr(0, 64) + "\" given twice");
    parts.push_back(std::move(part));
    pos = data_end + delim.size();
  }
}

}  // namespace clshade::server
