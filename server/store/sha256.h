// SHA-256 for the content-addressed stores (mesh and G-buffer ids are "sha256:<hex>") and for API
// key hashes: OpenSSL's libcrypto (EVP), which uses the CPU's SHA extensions where it has them.
// The one home of hashing in the server; checked against the FIPS 180-4 vectors in
// tests/server/http_test.cpp, and timed against the former hand-written code in bench/auth_bench.
#pragma once
#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

typedef struct evp_md_ctx_st EVP_MD_CTX;

namespace clshade::server {

// Incremental hashing (uploads arrive in pieces). Not copyable; one per hash.
class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;
  void update(const void* data, std::size_t size);
  std::array<std::uint8_t, 32> digest();  // finishes the hash
  std::string hex_digest();               // finishes the hash; lower-case hex, 64 characters

 private:
  EVP_MD_CTX* ctx_;
};

std::array<std::uint8_t, 32> sha256_bytes(std::string_view data);
// Lower-case hex SHA-256 of `data`.
std::string sha256_hex(std::string_view data);
std::string to_hex(const std::array<std::uint8_t, 32>& digest);

// True for exactly 64 lower-case hex digits (the form every stored id uses after "sha256:").
bool is_sha256_hex(std::string_view s);

}  // namespace clshade::server
