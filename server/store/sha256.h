// SHA-256 (FIPS 180-4) for the content-addressed stores: mesh and G-buffer ids are "sha256:<hex>".
// Small and dependency-free; checked against the FIPS test vectors in tests/server/http_test.cpp.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace clshade::server {

class Sha256 {
 public:
  Sha256();
  void update(const void* data, std::size_t size);
  std::string hex_digest();  // finishes the hash; lower-case hex, 64 characters

 private:
  void block(const std::uint8_t* p);
  std::uint32_t h_[8];
  std::uint8_t buf_[64];
  std::size_t buf_len_ = 0;
  std::uint64_t total_ = 0;
};

// Lower-case hex SHA-256 of `data`.
std::string sha256_hex(std::string_view data);

// True for exactly 64 lower-case hex digits (the form every stored id uses after "sha256:").
bool is_sha256_hex(std::string_view s);

}  // namespace clshade::server
