// API keys and access checks: the key file's strict reader, the Authorization parser, the
// constant-time key match, the failed-attempt throttle and the trusted-proxy rule. Keys exist here
// only while one request is checked; logs carry the reason and the client address, never a key.
#include "server/http/auth.h"
#include "server/json_text.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <ctime>
#include <fstream>
#include <iostream>
#include <set>
#include <sstream>

#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include <nlohmann/json.hpp>
#include <openssl/crypto.h>
#include <openssl/rand.h>

namespace clshade::server {
namespace {

using json = nlohmann::json;

constexpr std::size_t kMaxKeyFileBytes = 16u << 20;
constexpr std::size_t kMaxKeyBytes = 4096;  // longer presented keys are malformed (bounds the hash)

std::string now_utc() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

bool iequals(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (std::tolower(static_cast<unsigned char>(a[i])) != std::tolower(static_cast<unsigned char>(b[i]))) return false;
  return true;
}

int hex_value(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

// Standard base64 (RFC 4648 section 4), padding optional but never wrong; false on anything else.
bool base64_decode(std::string_view in, std::string* out) {
  std::size_t n = in.size();
  std::size_t pad = 0;
  while (n > 0 && in[n - 1] == '=' && pad < 2) {
    --n;
    ++pad;
  }
  if (pad > 0 && (n + pad) % 4 != 0) return false;
  if (n % 4 == 1) return false;
  out->clear();
  out->reserve(n / 4 * 3 + 2);
  std::uint32_t acc = 0;
  int bits = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const char c = in[i];
    int v;
    if (c >= 'A' && c <= 'Z') v = c - 'A';
    else if (c >= 'a' && c <= 'z') v = c - 'a' + 26;
    else if (c >= '0' && c <= '9') v = c - '0' + 52;
    else if (c == '+') v = 62;
    else if (c == '/') v = 63;
    else return false;
    acc = (acc << 6) | static_cast<std::uint32_t>(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out->push_back(static_cast<char>((acc >> bits) & 0xFF));
    }
  }
  return (acc & ((1u << bits) - 1)) == 0;  // the unused low bits of the last symbol must be zero
}

Role parse_role(const json& v, const std::string& where) {
  if (v.is_string()) {
    if (v == "user") return Role::user;
    if (v == "admin") return Role::admin;
  }
  throw KeyFileError(where + ": must be \"user\" or \"admin\"");
}

Quotas parse_quotas(const json& j, const std::string& where, Quotas q) {
  if (!j.is_object()) throw KeyFileError(where + ": must be an object of quotas");
  for (const auto& [name, v] : j.items()) {
    std::uint64_t* field = name == "queued_jobs"          ? &q.queued_jobs
                           : name == "concurrent_renders" ? &q.concurrent_renders
                           : name == "store_bytes"        ? &q.store_bytes
                           : name == "requests_per_minute" ? &q.requests_per_minute
                                                          : nullptr;
    if (!field)
      throw KeyFileError(where + "/" + name +
                         ": unknown quota (queued_jobs, concurrent_renders, store_bytes, requests_per_minute)");
    if (!v.is_number_unsigned()) throw KeyFileError(where + "/" + name + ": must be a non-negative integer (0: unlimited)");
    *field = v.get<std::uint64_t>();
  }
  return q;
}

std::vector<KeySet::Entry> parse_keys(const json& arr, const std::string& where) {
  if (!arr.is_array()) throw KeyFileError(where + ": must be an array of keys");
  std::vector<KeySet::Entry> out;
  std::set<std::array<std::uint8_t, 32>> seen;
  for (std::size_t i = 0; i < arr.size(); ++i) {
    const std::string at = where + "/" + std::to_string(i);
    const json& e = arr[i];
    if (!e.is_object()) throw KeyFileError(at + ": must be an object {\"tenant\", \"key\", \"role\"}");
    for (const auto& [name, v] : e.items())
      if (name != "tenant" && name != "key" && name != "role")
        throw KeyFileError(at + "/" + name + ": unknown field (tenant, key, role)");
    KeySet::Entry entry;
    if (!e.contains("tenant") || !e["tenant"].is_string() || !valid_tenant_name(e["tenant"].get<std::string>()))
      throw KeyFileError(at + "/tenant: must be 1-64 characters of A-Z a-z 0-9 _ . - (not starting with '.')");
    entry.tenant = e["tenant"].get<std::string>();
    const std::string key = e.contains("key") && e["key"].is_string() ? e["key"].get<std::string>() : "";
    bool good = key.size() == 7 + 64 && key.compare(0, 7, "sha256:") == 0;
    for (std::size_t k = 0; good && k < 32; ++k) {
      const int hi = hex_value(key[7 + 2 * k]), lo = hex_value(key[8 + 2 * k]);
      good = hi >= 0 && lo >= 0;
      if (good) entry.hash[k] = static_cast<std::uint8_t>(hi * 16 + lo);
    }
    if (!good)
      throw KeyFileError(at + "/key: must be \"sha256:\" and the 64 hex digits of the key's SHA-256 "
                              "(printf %s \"$KEY\" | sha256sum); the key itself is never written here");
    if (!seen.insert(entry.hash).second) throw KeyFileError(at + "/key: the same key is listed twice");
    entry.role = e.contains("role") ? parse_role(e["role"], at + "/role") : Role::user;
    out.push_back(std::move(entry));
  }
  return out;
}

// IPv4 -> 4 bytes (v4 = true); IPv6 -> 16 bytes, v4-mapped IPv6 -> its IPv4. False if neither.
bool parse_ip(std::string_view text, std::array<std::uint8_t, 16>* out, bool* v4) {
  std::string s(text);
  if (s.size() >= 2 && s.front() == '[' && s.back() == ']') s = s.substr(1, s.size() - 2);
  if (const auto pct = s.find('%'); pct != std::string::npos) s.resize(pct);  // zone id
  out->fill(0);
  in_addr a4{};
  if (::inet_pton(AF_INET, s.c_str(), &a4) == 1) {
    std::memcpy(out->data(), &a4, 4);
    *v4 = true;
    return true;
  }
  in6_addr a6{};
  if (::inet_pton(AF_INET6, s.c_str(), &a6) != 1) return false;
  static const std::uint8_t kMapped[12] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xFF, 0xFF};
  if (std::memcmp(a6.s6_addr, kMapped, 12) == 0) {
    std::memcpy(out->data(), a6.s6_addr + 12, 4);
    *v4 = true;
    return true;
  }
  std::memcpy(out->data(), a6.s6_addr, 16);
  *v4 = false;
  return true;
}

std::string format_ip(const std::array<std::uint8_t, 16>& a, bool v4) {
  char buf[INET6_ADDRSTRLEN] = {};
  ::inet_ntop(v4 ? AF_INET : AF_INET6, a.data(), buf, sizeof buf);
  return buf;
}

// An X-Forwarded-For entry: "1.2.3.4", "1.2.3.4:5678", "2001:db8::1", "[2001:db8::1]:5678".
bool parse_forwarded_ip(std::string_view e, std::array<std::uint8_t, 16>* out, bool* v4) {
  e = trim(e);
  if (parse_ip(e, out, v4)) return true;
  if (!e.empty() && e.front() == '[') {
    const auto close = e.find(']');
    return close != std::string_view::npos && parse_ip(e.substr(0, close + 1), out, v4);
  }
  const auto colon = e.rfind(':');
  return colon != std::string_view::npos && e.find(':') == colon && parse_ip(e.substr(0, colon), out, v4) && *v4;
}

// The throttle's unit: an IPv4 address, or an IPv6 /64 (one host usually holds a whole /64).
std::string throttle_key(const std::string& address) {
  std::array<std::uint8_t, 16> a{};
  bool v4 = false;
  if (!parse_ip(address, &a, &v4)) return address;
  if (v4) return format_ip(a, true);
  std::fill(a.begin() + 8, a.end(), 0);
  return format_ip(a, false) + "/64";
}

const char* kChallenge = "Bearer realm=\"clshade\"";
const char* kInvalidChallenge = "Bearer realm=\"clshade\", error=\"invalid_token\"";
const char* kBasicChallenge = "Basic realm=\"clshade\", charset=\"UTF-8\"";

}  // namespace

const char* role_name(Role r) { return r == Role::admin ? "admin" : "user"; }

Principal Principal::anonymous_admin() {
  Principal p;
  p.tenant = "anonymous";
  p.role = Role::admin;
  p.anonymous = true;
  return p;
}

bool valid_tenant_name(std::string_view name) {
  if (name.empty() || name.size() > 64 || name.front() == '.') return false;
  return std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '.' ||
           c == '-';
  });
}

Quotas KeySet::quotas(const std::string& tenant) const {
  const auto it = tenants.find(tenant);
  return it == tenants.end() ? defaults : it->second;
}

std::vector<std::string> KeySet::tenant_names() const {
  std::set<std::string> names;
  for (const Entry& e : keys) names.insert(e.tenant);
  for (const auto& [t, q] : tenants) names.insert(t);
  return {names.begin(), names.end()};
}

static std::uint64_t hash_prefix(const std::array<std::uint8_t, 32>& h) {
  std::uint64_t v = 0;
  std::memcpy(&v, h.data(), sizeof v);
  return v;
}

void KeySet::build_index() {
  index_.clear();
  index_.reserve(keys.size());
  for (std::size_t i = 0; i < keys.size(); ++i) index_.emplace(hash_prefix(keys[i].hash), i);
}

const KeySet::Entry* KeySet::find(const std::array<std::uint8_t, 32>& hash) const {
  const auto [begin, end] = index_.equal_range(hash_prefix(hash));
  const Entry* found = nullptr;
  for (auto it = begin; it != end; ++it)
    if (CRYPTO_memcmp(hash.data(), keys[it->second].hash.data(), hash.size()) == 0) found = &keys[it->second];
  return found;
}

KeySet parse_key_file(std::string_view text, const Quotas& defaults) {
  const json j = json::parse(text.begin(), text.end(), nullptr, false);
  if (j.is_discarded()) throw KeyFileError("/: not valid JSON");
  KeySet ks;
  ks.defaults = defaults;
  if (j.is_array()) {
    ks.keys = parse_keys(j, "");
    ks.build_index();
    return ks;
  }
  if (!j.is_object()) throw KeyFileError("/: must be an array of keys or an object {\"keys\", \"defaults\", \"tenants\"}");
  for (const auto& [name, v] : j.items())
    if (name != "keys" && name != "defaults" && name != "tenants")
      throw KeyFileError("/" + name + ": unknown field (keys, defaults, tenants)");
  if (!j.contains("keys")) throw KeyFileError("/keys: is required");
  ks.keys = parse_keys(j["keys"], "/keys");
  if (j.contains("defaults")) ks.defaults = parse_quotas(j["defaults"], "/defaults", ks.defaults);
  if (j.contains("tenants")) {
    if (!j["tenants"].is_object()) throw KeyFileError("/tenants: must be an object {TENANT: QUOTAS}");
    for (const auto& [t, q] : j["tenants"].items()) {
      if (!valid_tenant_name(t)) throw KeyFileError("/tenants/" + t + ": not a valid tenant name");
      ks.tenants[t] = parse_quotas(q, "/tenants/" + t, ks.defaults);
    }
  }
  ks.build_index();
  return ks;
}

NewKey make_api_key(const std::string& tenant, Role role) {
  if (!valid_tenant_name(tenant))
    throw std::invalid_argument("tenant: must be 1-64 characters of A-Z a-z 0-9 _ . - (not starting with '.')");
  std::array<std::uint8_t, 32> raw{};
  if (RAND_bytes(raw.data(), static_cast<int>(raw.size())) != 1) throw std::runtime_error("RAND_bytes failed");
  NewKey k;
  k.key = to_hex(raw);
  OPENSSL_cleanse(raw.data(), raw.size());
  const std::string hash = "sha256:" + sha256_hex(k.key);
  k.entry = json_text(json{{"tenant", tenant}, {"key", hash}, {"role", role_name(role)}});
  return k;
}

Credential parse_authorization(std::string_view header) {
  Credential c;
  header = trim(header);
  if (header.empty()) return c;
  c.kind = Credential::Kind::malformed;
  const auto space = header.find_first_of(" \t");
  const std::string_view scheme = header.substr(0, space);
  const std::string_view rest = space == std::string_view::npos ? std::string_view() : trim(header.substr(space));
  const bool printable = std::all_of(rest.begin(), rest.end(), [](char ch) { return ch > 0x20 && ch < 0x7F; });
  if (iequals(scheme, "Bearer")) {
    if (rest.empty()) c.why = "empty Bearer token";
    else if (!printable) c.why = "the Bearer token must be one word of visible ASCII";
    else if (rest.size() > kMaxKeyBytes) c.why = "the Bearer token is too long";
    else {
      c.kind = Credential::Kind::key;
      c.key = std::string(rest);
    }
    return c;
  }
  if (iequals(scheme, "Basic")) {
    std::string decoded;
    if (rest.empty()) c.why = "empty Basic credentials";
    else if (!printable || rest.size() > 2 * kMaxKeyBytes || !base64_decode(rest, &decoded))
      c.why = "Basic credentials must be base64 of USER:KEY";
    else if (decoded.find(':') == std::string::npos) c.why = "Basic credentials must be USER:KEY (the key is the password)";
    else if (decoded.size() == decoded.find(':') + 1) c.why = "empty key in Basic credentials";
    else {
      c.kind = Credential::Kind::key;
      c.key = decoded.substr(decoded.find(':') + 1);
    }
    OPENSSL_cleanse(decoded.data(), decoded.size());
    return c;
  }
  c.why = "unsupported Authorization scheme (use Bearer KEY, or Basic with the key as the password)";
  return c;
}

// ---- FailureThrottle ----

FailureThrottle::FailureThrottle(int burst, double window_s, std::size_t max_addresses)
    : burst_(std::max(1, burst)), rate_(std::max(1, burst) / std::max(window_s, 1e-3)),
      max_addresses_(std::max<std::size_t>(16, max_addresses)) {}

double FailureThrottle::level(const Bucket& b, Clock::time_point now) const {
  const double dt = std::chrono::duration<double>(now - b.at).count();
  return std::min(burst_, b.tokens + std::max(0.0, dt) * rate_);
}

double FailureThrottle::blocked_for(const std::string& address, Clock::time_point now) {
  std::lock_guard<std::mutex> lock(mu_);
  if (buckets_.empty()) return 0;
  const auto it = buckets_.find(throttle_key(address));
  if (it == buckets_.end()) return 0;
  const double lvl = level(it->second, now);
  return lvl >= 1 ? 0 : (1 - lvl) / rate_;
}

void FailureThrottle::failed(const std::string& address, Clock::time_point now) {
  std::lock_guard<std::mutex> lock(mu_);
  const std::string key = throttle_key(address);
  auto it = buckets_.find(key);
  if (it == buckets_.end()) {
    if (buckets_.size() >= max_addresses_) sweep(now);
    it = buckets_.emplace(key, Bucket{burst_, now}).first;
  }
  it->second.tokens = std::max(0.0, level(it->second, now) - 1);
  it->second.at = now;
}

void FailureThrottle::sweep(Clock::time_point now) {
  for (auto it = buckets_.begin(); it != buckets_.end();)  // full buckets are the same as none
    it = level(it->second, now) >= burst_ ? buckets_.erase(it) : std::next(it);
  // Still full (a spread attack): forget the least-blocked tenth, so memory stays bounded.
  if (buckets_.size() >= max_addresses_) {
    std::vector<std::pair<double, std::string>> by_level;
    for (const auto& [k, b] : buckets_) by_level.emplace_back(level(b, now), k);
    std::sort(by_level.begin(), by_level.end(), std::greater<>());
    for (std::size_t i = 0; i < by_level.size() / 10 + 1; ++i) buckets_.erase(by_level[i].second);
  }
}

std::size_t FailureThrottle::tracked() const {
  std::lock_guard<std::mutex> lock(mu_);
  return buckets_.size();
}

// ---- TenantRate ----

double TenantRate::take(const std::string& tenant, std::uint64_t per_minute, Clock::time_point now) {
  if (per_minute == 0) return 0;
  const double rate = static_cast<double>(per_minute) / 60.0;             // tokens per second
  const double cap = std::max(1.0, static_cast<double>(per_minute) / 10.0);  // a tenth of a minute's
  std::lock_guard<std::mutex> lock(mu_);
  Bucket& b = buckets_.try_emplace(tenant, Bucket{cap, now}).first->second;
  const double dt = std::max(0.0, std::chrono::duration<double>(now - b.at).count());
  b.tokens = std::min(cap, b.tokens + dt * rate);
  b.at = now;
  if (b.tokens >= 1) {
    b.tokens -= 1;
    return 0;
  }
  return (1 - b.tokens) / rate;
}

// ---- ProxyTrust ----

ProxyTrust::ProxyTrust(std::string_view cidrs) {
  std::size_t start = 0;
  while (start <= cidrs.size()) {
    const std::size_t comma = std::min(cidrs.find(',', start), cidrs.size());
    const std::string_view item = trim(cidrs.substr(start, comma - start));
    start = comma + 1;
    if (item.empty()) continue;
    Net n;
    const auto slash = item.find('/');
    if (!parse_ip(item.substr(0, slash), &n.addr, &n.v4))
      throw std::invalid_argument("--trusted-proxies: \"" + std::string(item) + "\" is not an address or CIDR");
    const int max_bits = n.v4 ? 32 : 128;
    n.bits = max_bits;
    if (slash != std::string_view::npos) {
      const std::string bits(item.substr(slash + 1));
      if (bits.empty() || bits.size() > 3 || bits.find_first_not_of("0123456789") != std::string::npos ||
          std::stoi(bits) > max_bits)
        throw std::invalid_argument("--trusted-proxies: \"" + std::string(item) + "\" has a bad prefix length");
      n.bits = std::stoi(bits);
    }
    nets_.push_back(n);
  }
}

bool ProxyTrust::trusted(std::string_view address) const {
  std::array<std::uint8_t, 16> a{};
  bool v4 = false;
  if (!parse_ip(address, &a, &v4)) return false;
  for (const Net& n : nets_) {
    if (n.v4 != v4) continue;
    int bits = n.bits;
    bool match = true;
    for (int i = 0; match && bits > 0; ++i, bits -= 8) {
      const auto mask = static_cast<std::uint8_t>(bits >= 8 ? 0xFF : 0xFF << (8 - bits));
      match = (a[i] & mask) == (n.addr[i] & mask);
    }
    if (match) return true;
  }
  return false;
}

std::string ProxyTrust::client_address(std::string_view peer, std::string_view forwarded_for) const {
  std::array<std::uint8_t, 16> a{};
  bool v4 = false;
  const std::string peer_text = parse_ip(peer, &a, &v4) ? format_ip(a, v4) : std::string(peer);
  if (nets_.empty() || !trusted(peer_text) || trim(forwarded_for).empty()) return peer_text;
  std::string last = peer_text;  // right to left: every trusted hop vouches for the one before it
  std::size_t end = forwarded_for.size();
  for (;;) {
    const std::size_t comma = forwarded_for.rfind(',', end == 0 ? 0 : end - 1);
    const std::size_t begin = comma == std::string_view::npos || comma >= end ? 0 : comma + 1;
    if (!parse_forwarded_ip(forwarded_for.substr(begin, end - begin), &a, &v4)) return last;
    last = format_ip(a, v4);
    if (!trusted(last) || begin == 0) return last;
    end = begin - 1;
  }
}

std::string ProxyTrust::client_scheme(std::string_view peer, std::string_view forwarded_proto) const {
  if (nets_.empty() || !trusted(peer)) return "http";
  // One proxy sets one value (nginx: proxy_set_header, which replaces what the client sent); a
  // list means a chain, and the right-most entry is the one our own trusted proxy added.
  const std::size_t comma = forwarded_proto.rfind(',');
  std::string v(trim(comma == std::string_view::npos ? forwarded_proto : forwarded_proto.substr(comma + 1)));
  for (char& ch : v) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  return v == "https" ? "https" : "http";
}

bool is_loopback_host(const std::string& host) {
  if (host.empty()) return false;
  std::string h = host;
  if (h.size() >= 2 && h.front() == '[' && h.back() == ']') h = h.substr(1, h.size() - 2);
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* res = nullptr;
  if (::getaddrinfo(h.c_str(), nullptr, &hints, &res) != 0 || !res) return false;
  bool all = true;
  for (addrinfo* p = res; p; p = p->ai_next) {
    if (p->ai_family == AF_INET) {
      const auto* sin = reinterpret_cast<const sockaddr_in*>(p->ai_addr);
      all = all && (ntohl(sin->sin_addr.s_addr) >> 24) == 127;
    } else if (p->ai_family == AF_INET6) {
      const auto* sin6 = reinterpret_cast<const sockaddr_in6*>(p->ai_addr);
      const bool mapped_loopback = IN6_IS_ADDR_V4MAPPED(&sin6->sin6_addr) && sin6->sin6_addr.s6_addr[12] == 127;
      all = all && (IN6_IS_ADDR_LOOPBACK(&sin6->sin6_addr) || mapped_loopback);
    } else {
      all = false;
    }
  }
  ::freeaddrinfo(res);
  return all;
}

// ---- Authenticator ----

Authenticator::Authenticator(AuthOptions options)
    : options_(std::move(options)), throttle_(options_.fail_burst, options_.fail_window_s) {
  if (anonymous()) return;
  std::string error;
  if (!reload(&error)) throw KeyFileError("--api-keys " + options_.key_file + ": " + error);
}

void Authenticator::log(const std::string& line) const {
  if (options_.log) options_.log(line);
  else std::cerr << line << std::endl;
}

bool Authenticator::reload(std::string* error) {
  if (anonymous()) return true;
  std::string why;
  std::shared_ptr<const KeySet> fresh;
  std::ifstream in(options_.key_file, std::ios::binary);
  if (!in) {
    why = "cannot open the file";
  } else {
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (text.size() > kMaxKeyFileBytes) {
      why = "the file is larger than 16 MiB";
    } else {
      try {
        fresh = std::make_shared<const KeySet>(parse_key_file(text, options_.defaults));
        if (fresh->keys.empty()) why = "the file lists no keys";
      } catch (const KeyFileError& e) {
        why = e.what();
      } catch (const std::exception& e) {
        why = std::string("unreadable: ") + e.what();
      }
    }
  }
  std::lock_guard<std::mutex> lock(mu_);
  if (!why.empty()) {
    state_.last_error = why;
    if (error) *error = why;
    log(json_text(json{{"event", "api_keys_not_loaded"},
                       {"file", options_.key_file},
                       {"error", why},
                       {"kept_keys", keys_ ? keys_->keys.size() : 0}}));
    return false;
  }
  keys_ = fresh;
  state_.keys = fresh->keys.size();
  state_.tenants = fresh->tenant_names().size();
  state_.loaded_at = now_utc();
  state_.last_error.clear();
  log(json_text(json{{"event", "api_keys_loaded"}, {"file", options_.key_file}, {"keys", state_.keys}, {"tenants", state_.tenants}}));
  return true;
}

std::shared_ptr<const KeySet> Authenticator::keys() const {
  std::lock_guard<std::mutex> lock(mu_);
  return keys_;
}

Quotas Authenticator::quotas(const std::string& tenant) const {
  const auto ks = keys();
  return ks ? ks->quotas(tenant) : options_.defaults;
}

Authenticator::State Authenticator::state() const {
  std::lock_guard<std::mutex> lock(mu_);
  return state_;
}

std::uint64_t Authenticator::failures(const std::string& reason) const {
  std::lock_guard<std::mutex> lock(mu_);
  const auto it = failures_.find(reason);
  return it == failures_.end() ? 0 : it->second;
}

std::map<std::string, std::uint64_t> Authenticator::failure_counts() const {
  std::lock_guard<std::mutex> lock(mu_);
  return failures_;
}

AuthResult Authenticator::deny(int status, std::string code, std::string message, const char* reason,
                               const std::string& client, std::string_view route, bool invalid_token) {
  AuthResult r;
  r.status = status;
  r.code = std::move(code);
  r.message = std::move(message);
  r.reason = reason;
  if (status == 401) {
    r.headers.emplace_back("WWW-Authenticate", invalid_token ? kInvalidChallenge : kChallenge);
    r.headers.emplace_back("WWW-Authenticate", kBasicChallenge);
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    ++failures_[reason];
  }
  if (invalid_token)  // a presented credential that failed: an attempt (logged, throttled)
    log(json_text(json{{"event", "auth_failed"}, {"reason", reason}, {"remote", client}, {"route", route}, {"tenant", nullptr}}));
  return r;
}

AuthResult Authenticator::check(Access access, std::string_view authorization, bool several,
                                const std::string& client, std::string_view route, Clock::time_point now) {
  AuthResult r;
  if (anonymous()) {
    r.ok = true;
    r.principal = Principal::anonymous_admin();
    return r;
  }
  if (access == Access::open) {
    r.ok = true;  // nobody: no tenant, no rights
    return r;
  }
  if (const double wait = throttle_.blocked_for(client, now); wait > 0) {
    AuthResult t = deny(429, "too_many_failed_attempts",
                        "too many failed authentication attempts from this address; retry later", "throttled",
                        client, route, false);
    t.headers.emplace_back("Retry-After", std::to_string(static_cast<long long>(std::ceil(wait))));
    return t;
  }
  Credential c = several ? Credential{Credential::Kind::malformed, "", "more than one Authorization header"}
                         : parse_authorization(authorization);
  if (c.kind == Credential::Kind::none)
    return deny(401, "unauthorized",
                "this route needs an API key: send Authorization: Bearer KEY (or Basic with the key as the password)",
                "missing", client, route, false);
  if (c.kind == Credential::Kind::malformed) {
    throttle_.failed(client, now);
    return deny(401, "unauthorized", std::string("malformed Authorization header: ") + c.why, "malformed", client,
                route, true);
  }
  const auto hash = sha256_bytes(c.key);
  OPENSSL_cleanse(c.key.data(), c.key.size());
  const auto ks = keys();
  const KeySet::Entry* found = ks ? ks->find(hash) : nullptr;
  if (!found) {
    throttle_.failed(client, now);
    return deny(401, "unauthorized", "the API key is not valid", "unknown_key", client, route, true);
  }
  const KeySet::Entry& e = *found;
  if (access == Access::admin && e.role != Role::admin)
    return deny(403, "forbidden", "this route needs a key with role \"admin\"", "forbidden", client, route, false);
  r.ok = true;
  r.principal.tenant = e.tenant;
  r.principal.role = e.role;
  r.principal.anonymous = false;
  return r;
}

}  // namespace clshade::server
