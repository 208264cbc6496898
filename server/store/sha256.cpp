#include "server/store/sha256.h"

#include <openssl/evp.h>

#include <stdexcept>

namespace clshade::server {
namespace {

// One fetched implementation for the process: OpenSSL 3 would otherwise look the algorithm up in
// a locked table on every init.
const EVP_MD* sha256_md() {
  static EVP_MD* md = EVP_MD_fetch(nullptr, "SHA256", nullptr);
  if (!md) throw std::runtime_error("OpenSSL: SHA256 is not available");
  return md;
}

[[noreturn]] void failed() { throw std::runtime_error("OpenSSL SHA-256 failed"); }

}  // namespace

Sha256::Sha256() : ctx_(EVP_MD_CTX_new()) {
  if (!ctx_ || EVP_DigestInit_ex2(ctx_, sha256_md(), nullptr) != 1) {
    EVP_MD_CTX_free(ctx_);
    failed();
  }
}

Sha256::~Sha256() { EVP_MD_CTX_free(ctx_); }

void Sha256::update(const void* data, std::size_t size) {
  if (EVP_DigestUpdate(ctx_, data, size) != 1) failed();
}

std::array<std::uint8_t, 32> Sha256::digest() {
  std::array<std::uint8_t, 32> out{};
  unsigned int len = 0;
  if (EVP_DigestFinal_ex(ctx_, out.data(), &len) != 1 || len != out.size()) failed();
  return out;
}

std::string Sha256::hex_digest() { return to_hex(digest()); }

std::array<std::uint8_t, 32> sha256_bytes(std::string_view data) {
  // One context per thread, reused: a key check runs on every request.
  struct Ctx {
    EVP_MD_CTX* p = EVP_MD_CTX_new();
    ~Ctx() { EVP_MD_CTX_free(p); }
  };
  thread_local Ctx ctx;
  std::array<std::uint8_t, 32> out{};
  unsigned int len = 0;
  if (!ctx.p || EVP_DigestInit_ex2(ctx.p, sha256_md(), nullptr) != 1 ||
      EVP_DigestUpdate(ctx.p, data.data(), data.size()) != 1 ||
      EVP_DigestFinal_ex(ctx.p, out.data(), &len) != 1 || len != out.size())
    failed();
  return out;
}

std::string sha256_hex(std::string_view data) { return to_hex(sha256_bytes(data)); }

std::string to_hex(const std::array<std::uint8_t, 32>& digest) {
  static const char* kHex = "0123456789abcdef";
  std::string s;
  s.reserve(64);
  for (std::uint8_t b : digest) {
    s += kHex[b >> 4];
    s += kHex[b & 15];
  }
  return s;
}

bool is_sha256_hex(std::string_view s) {
  if (s.size() != 64) return false;
  for (char c : s)
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  return true;
}

}  // namespace clshade::server
