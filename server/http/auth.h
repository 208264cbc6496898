// Who is calling: API keys (hashes only, read from --api-keys, re-read on SIGHUP), the
// Authorization header (Bearer, or Basic with the key as the password), per-route access rules,
// per-tenant quotas from the same file, a throttle on failed attempts per client address, and which
// X-Forwarded-For hop to believe. No sockets and no httplib: the HTTP edge feeds it header values.
#pragma once
#include <array>
#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "server/store/sha256.h"

namespace clshade::server {

enum class Role { user, admin };
const char* role_name(Role r);

// What a route asks of its caller (a field of every route in the route table).
enum class Access {
  open,   // no key: /healthz, /readyz, /openapi.json
  key,    // any valid key (any role); the default for every route
  admin,  // a key with role "admin" (403 for "user")
};

// The caller of one request. A default Principal is nobody: no tenant, no admin rights (what an
// open route sees when keys are configured).
struct Principal {
  std::string tenant;       // the key's tenant; "anonymous" without a key file; empty: nobody
  Role role = Role::user;
  bool anonymous = false;   // no key file: the one anonymous principal, an admin (sees everything)
  bool admin() const { return role == Role::admin; }
  static Principal anonymous_admin();
};

// Per-tenant limits; 0 means unlimited.
struct Quotas {
  std::uint64_t queued_jobs = 100;        // unfinished (queued + running) jobs
  std::uint64_t concurrent_renders = 0;   // synchronous worker calls in flight (renders, relights, imports)
  std::uint64_t store_bytes = 0;          // bytes of the blobs and job files the tenant holds
  std::uint64_t requests_per_minute = 0;  // requests to routes that take a key, per replica (TenantRate)
};

// The parsed key file. Two forms are accepted:
//   [{"tenant": T, "key": "sha256:<64 hex>", "role": "user"|"admin"}, ...]
//   {"keys": [...as above...], "defaults": QUOTAS, "tenants": {T: QUOTAS, ...}}
// with QUOTAS = {"queued_jobs": N, "concurrent_renders": N, "store_bytes": N,
// "requests_per_minute": N} (each optional).
struct KeySet {
  struct Entry {
    std::string tenant;
    std::array<std::uint8_t, 32> hash{};  // sha256 of the key's bytes
    Role role = Role::user;
  };
  std::vector<Entry> keys;
  Quotas defaults;
  std::map<std::string, Quotas> tenants;  // overrides, field by field over `defaults`

  Quotas quotas(const std::string& tenant) const;
  std::vector<std::string> tenant_names() const;  // every tenant with a key or a quota entry, sorted
  // The entry whose hash equals `hash`, or null. The candidates are found by the hash's first 8
  // bytes (timing then depends only on the SHA-256 of what the client sent, which tells it nothing
  // about any key), and the whole hash is compared in constant time (CRYPTO_memcmp).
  const Entry* find(const std::array<std::uint8_t, 32>& hash) const;
  void build_index();  // after `keys` changed (parse_key_file calls it)

 private:
  std::unordered_multimap<std::uint64_t, std::size_t> index_;  // hash prefix -> entry
};

// A key file that breaks a rule: what() is "JSON_POINTER: RULE" (never a key or a hash).
struct KeyFileError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// `defaults`: the quotas before the file's own "defaults" apply.
KeySet parse_key_file(std::string_view text, const Quotas& defaults = {});

// Tenant names become folder names in the store: 1-64 of [A-Za-z0-9_.-], not starting with '.'.
bool valid_tenant_name(std::string_view name);

// A new random key (32 bytes from the OS CSPRNG, as 64 hex digits) and its key-file entry.
struct NewKey {
  std::string key;    // shown once; never stored by the server
  std::string entry;  // {"tenant": ..., "key": "sha256:...", "role": ...}
};
NewKey make_api_key(const std::string& tenant, Role role);

// The credential in an Authorization header value, or why there is none.
struct Credential {
  enum class Kind { none, key, malformed } kind = Kind::none;
  std::string key;     // the presented key (kind == key); never logged
  const char* why = "";  // kind == malformed: what is wrong, for the client and the log
};
Credential parse_authorization(std::string_view header);

// Token buckets per client address: `burst` failed attempts at once, refilled at burst/window_s per
// second. An address with an empty bucket is refused (429) without its key being looked at.
class FailureThrottle {
 public:
  using Clock = std::chrono::steady_clock;
  FailureThrottle(int burst, double window_s, std::size_t max_addresses = 65536);
  // Seconds until the address may try again (0: it may try now).
  double blocked_for(const std::string& address, Clock::time_point now);
  void failed(const std::string& address, Clock::time_point now);
  std::size_t tracked() const;

 private:
  struct Bucket {
    double tokens;
    Clock::time_point at;
  };
  double level(const Bucket& b, Clock::time_point now) const;
  void sweep(Clock::time_point now);  // caller holds mu_

  double burst_, rate_;
  std::size_t max_addresses_;
  mutable std::mutex mu_;
  std::unordered_map<std::string, Bucket> buckets_;
};

// The requests_per_minute quota: a token bucket per tenant holding a tenth of a minute's requests
// (at least 1), refilled at N/60 a second, so a tenant sends N a minute on average in bursts of N/10.
// Tenants come from the key file, so the table stays small.
class TenantRate {
 public:
  using Clock = std::chrono::steady_clock;
  // Takes one request from the tenant's bucket: 0 when it may go now, else the seconds until it may
  // (nothing taken). per_minute 0: unlimited.
  double take(const std::string& tenant, std::uint64_t per_minute, Clock::time_point now);

 private:
  struct Bucket {
    double tokens;
    Clock::time_point at;
  };
  std::mutex mu_;
  std::unordered_map<std::string, Bucket> buckets_;
};

// Which proxies may tell us the client's address (--trusted-proxies "CIDR,CIDR,...").
class ProxyTrust {
 public:
  ProxyTrust() = default;
  explicit ProxyTrust(std::string_view cidrs);  // throws std::invalid_argument naming the bad entry
  bool empty() const { return nets_.empty(); }
  bool trusted(std::string_view address) const;
  // The client address: the socket peer, unless the peer is a trusted proxy; then the right-most
  // X-Forwarded-For entry that is not itself a trusted proxy (a client can prepend anything).
  std::string client_address(std::string_view peer, std::string_view forwarded_for) const;
  // The scheme the client used: X-Forwarded-Proto ("http" or "https") when the peer is a trusted
  // proxy, else "http" (the server itself speaks only plain HTTP).
  std::string client_scheme(std::string_view peer, std::string_view forwarded_proto) const;

 private:
  struct Net {
    std::array<std::uint8_t, 16> addr{};
    int bits = 0;
    bool v4 = false;
  };
  std::vector<Net> nets_;
};

// True when every address `host` names is a loopback address (127/8, ::1, localhost).
bool is_loopback_host(const std::string& host);

struct AuthOptions {
  std::string key_file;          // empty: anonymous (allowed on loopback, or with allow_anonymous)
  int fail_burst = 20;           // failed attempts per address before 429 ...
  double fail_window_s = 60;     // ... refilled over this many seconds
  Quotas defaults;               // quotas of a tenant the file gives none (the file's "defaults" win)
  std::function<void(const std::string&)> log;  // one JSON line per event (default: stderr)
};

// The answer for one request: a principal, or the error to send.
struct AuthResult {
  bool ok = false;
  Principal principal;
  int status = 200;         // 401, 403 or 429 when !ok
  std::string code, message;
  const char* reason = "";  // when !ok: missing, malformed, unknown_key, forbidden or throttled
  std::vector<std::pair<std::string, std::string>> headers;  // WWW-Authenticate, Retry-After
};

class Authenticator {
 public:
  using Clock = FailureThrottle::Clock;
  // Reads the key file once (throws KeyFileError or std::runtime_error when it cannot be used).
  explicit Authenticator(AuthOptions options);

  bool anonymous() const { return options_.key_file.empty(); }
  // Re-reads the key file (SIGHUP). On any problem the old keys stay and *error says why.
  bool reload(std::string* error);
  // Never throws. `authorization` is the Authorization header value ("" when absent), `client` the
  // client address (for the throttle and the log), `route` the route template (for the log).
  AuthResult check(Access access, std::string_view authorization, bool several_authorization_headers,
                   const std::string& client, std::string_view route, Clock::time_point now = Clock::now());
  std::shared_ptr<const KeySet> keys() const;
  Quotas quotas(const std::string& tenant) const;
  // Key file state for /v1/info (admins): keys, tenants, last reload, last error.
  struct State {
    std::size_t keys = 0, tenants = 0;
    std::string loaded_at, last_error;
  };
  State state() const;
  std::uint64_t failures(const std::string& reason) const;  // counted by reason (for /metrics)
  std::map<std::string, std::uint64_t> failure_counts() const;

 private:
  void log(const std::string& line) const;
  AuthResult deny(int status, std::string code, std::string message, const char* reason,
                  const std::string& client, std::string_view route, bool invalid_token);

  AuthOptions options_;
  FailureThrottle throttle_;
  mutable std::mutex mu_;
  std::shared_ptr<const KeySet> keys_;
  State state_;
  std::map<std::string, std::uint64_t> failures_;
};

}  // namespace clshade::server
