// Unit tests of server/http/auth: the key file's rules, Authorization parsing (Bearer, Basic, the
// malformed forms), the constant-time match, roles, the failed-attempt throttle, SIGHUP-style reload
// keeping old keys on a bad file, trusted proxies and X-Forwarded-For, loopback detection.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include "server/http/auth.h"

using namespace clshade::server;
using json = nlohmann::json;
namespace fs = std::filesystem;

namespace {

std::string hashed(const std::string& key) { return "sha256:" + to_hex(sha256_bytes(key)); }

std::string b64(const std::string& in) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  auto byte = [&](std::size_t i) { return i < in.size() ? static_cast<unsigned>(static_cast<unsigned char>(in[i])) : 0u; };
  std::string out;
  for (std::size_t i = 0; i < in.size(); i += 3) {
    const unsigned v = byte(i) << 16 | byte(i + 1) << 8 | byte(i + 2);
    out += k[v >> 18];
    out += k[(v >> 12) & 63];
    out += i + 1 < in.size() ? k[(v >> 6) & 63] : '=';
    out += i + 2 < in.size() ? k[v & 63] : '=';
  }
  return out;
}

std::string temp_file(const std::string& name, const std::string& text) {
  const fs::path dir = fs::temp_directory_path() / ("clshade-auth-test-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const fs::path p = dir / name;
  std::ofstream(p, std::ios::binary | std::ios::trunc) << text;
  return p.string();
}

std::string expect_key_file_error(const std::string& text) {
  try {
    parse_key_file(text);
  } catch (const KeyFileError& e) {
    return e.what();
  }
  ADD_FAILURE() << "accepted: " << text;
  return "";
}

const std::string kAlice = "alice-key-0123456789abcdef0123456789abcdef";
const std::string kBob = "bob-key-fedcba9876543210fedcba9876543210";
const std::string kRoot = "root-key-00112233445566778899aabbccddeeff";

std::string three_keys() {
  return json{{"keys",
               {{{"tenant", "alice"}, {"key", hashed(kAlice)}, {"role", "user"}},
                {{"tenant", "bob"}, {"key", hashed(kBob)}},
                {{"tenant", "ops"}, {"key", hashed(kRoot)}, {"role", "admin"}}}},
              {"defaults", {{"queued_jobs", 5}, {"concurrent_renders", 2}}},
              {"tenants", {{"bob", {{"store_bytes", 1000}, {"requests_per_minute", 30}}}}}}
      .dump();
}

struct Logged {
  std::vector<std::string> lines;
  AuthOptions options(const std::string& file) {
    AuthOptions o;
    o.key_file = file;
    o.fail_burst = 3;
    o.fail_window_s = 30;
    o.log = [this](const std::string& l) { lines.push_back(l); };
    return o;
  }
};

}  // namespace

TEST(AuthSha256, LibcryptoMatchesFipsVectors) {
  EXPECT_EQ(to_hex(sha256_bytes("")), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(to_hex(sha256_bytes("abc")), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(to_hex(sha256_bytes("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq")),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
}

TEST(KeyFile, BothFormsAndQuotas) {
  const KeySet a = parse_key_file(json::array({{{"tenant", "t1"}, {"key", hashed("k")}, {"role", "admin"}}}).dump());
  ASSERT_EQ(a.keys.size(), 1u);
  EXPECT_EQ(a.keys[0].tenant, "t1");
  EXPECT_EQ(a.keys[0].role, Role::admin);
  EXPECT_EQ(a.keys[0].hash, sha256_bytes("k"));
  EXPECT_EQ(a.quotas("t1").queued_jobs, Quotas{}.queued_jobs);

  const KeySet b = parse_key_file(three_keys());
  ASSERT_EQ(b.keys.size(), 3u);
  EXPECT_EQ(b.keys[1].role, Role::user);  // role defaults to user
  EXPECT_EQ(b.quotas("alice").queued_jobs, 5u);
  EXPECT_EQ(b.quotas("alice").concurrent_renders, 2u);
  EXPECT_EQ(b.quotas("alice").store_bytes, 0u);
  EXPECT_EQ(b.quotas("bob").store_bytes, 1000u);
  EXPECT_EQ(b.quotas("bob").requests_per_minute, 30u);
  EXPECT_EQ(b.quotas("alice").requests_per_minute, 0u);
  EXPECT_EQ(b.quotas("bob").queued_jobs, 5u);  // per-tenant entries override the defaults field by field
  EXPECT_EQ(b.tenant_names(), (std::vector<std::string>{"alice", "bob", "ops"}));
  // Upper-case hex is the same hash.
  std::string upper = hashed("k");
  for (std::size_t i = 7; i < upper.size(); ++i) upper[i] = static_cast<char>(std::toupper(upper[i]));
  EXPECT_EQ(parse_key_file(json::array({{{"tenant", "t"}, {"key", upper}}}).dump()).keys[0].hash, sha256_bytes("k"));
}

TEST(KeyFile, EveryRuleNamesItsPathAndNeverAKey) {
  const std::string h = hashed("k");
  EXPECT_EQ(expect_key_file_error("{"), "/: not valid JSON");
  EXPECT_EQ(expect_key_file_error("3"), "/: must be an array of keys or an object {\"keys\", \"defaults\", \"tenants\"}");
  EXPECT_EQ(expect_key_file_error("{}"), "/keys: is required");
  EXPECT_EQ(expect_key_file_error(R"({"keys": [], "extra": 1})"), "/extra: unknown field (keys, defaults, tenants)");
  EXPECT_EQ(expect_key_file_error(R"([1])"), "/0: must be an object {\"tenant\", \"key\", \"role\"}");
  EXPECT_EQ(expect_key_file_error(R"([{"tenant": "a", "key": ")" + h + R"(", "tennant": "b"}])"),
            "/0/tennant: unknown field (tenant, key, role)");
  EXPECT_EQ(expect_key_file_error(R"([{"key": ")" + h + R"("}])").substr(0, 10), "/0/tenant:");
  for (const char* bad : {"", ".hidden", "a/b", "..", "with space", "\xc3\xa9"})
    EXPECT_EQ(expect_key_file_error(json::array({{{"tenant", bad}, {"key", h}}}).dump()).substr(0, 10), "/0/tenant:")
        << bad;
  EXPECT_EQ(expect_key_file_error(json::array({{{"tenant", std::string(65, 'a')}, {"key", h}}}).dump()).substr(0, 10),
            "/0/tenant:");
  // A plain key where a hash belongs is refused, and the message does not repeat it.
  const std::string plain = "my-secret-plaintext-key";
  const std::string msg = expect_key_file_error(json::array({{{"tenant", "a"}, {"key", plain}}}).dump());
  EXPECT_EQ(msg.substr(0, 7), "/0/key:");
  EXPECT_EQ(msg.find(plain), std::string::npos);
  for (const std::string& bad : {h.substr(0, 70), h + "0", "sha1:" + h.substr(7), "sha256:" + std::string(64, 'g')})
    EXPECT_EQ(expect_key_file_error(json::array({{{"tenant", "a"}, {"key", bad}}}).dump()).substr(0, 7), "/0/key:");
  EXPECT_EQ(expect_key_file_error(json::array({{{"tenant", "a"}, {"key", h}}, {{"tenant", "b"}, {"key", h}}}).dump()),
            "/1/key: the same key is listed twice");
  EXPECT_EQ(expect_key_file_error(json::array({{{"tenant", "a"}, {"key", h}, {"role", "root"}}}).dump()),
            "/0/role: must be \"user\" or \"admin\"");
  EXPECT_EQ(expect_key_file_error(R"({"keys": [], "defaults": {"queued_jobs": -1}})"),
            "/defaults/queued_jobs: must be a non-negative integer (0: unlimited)");
  EXPECT_EQ(expect_key_file_error(R"({"keys": [], "defaults": {"queue": 1}})"),
            "/defaults/queue: unknown quota (queued_jobs, concurrent_renders, store_bytes, requests_per_minute)");
  EXPECT_EQ(expect_key_file_error(R"({"keys": [], "tenants": {"a": {"store_bytes": 1.5}}})"),
            "/tenants/a/store_bytes: must be a non-negative integer (0: unlimited)");
  EXPECT_EQ(expect_key_file_error(R"({"keys": [], "tenants": {"../x": {}}})"),
            "/tenants/../x: not a valid tenant name");
}

TEST(KeyFile, FindComparesTheWholeHash) {
  KeySet ks;
  for (int i = 0; i < 3; ++i) {  // three hashes sharing the 8-byte prefix the index uses
    KeySet::Entry e;
    e.tenant = "t" + std::to_string(i);
    e.hash.fill(0xAB);
    e.hash[31] = static_cast<std::uint8_t>(i);
    ks.keys.push_back(e);
  }
  ks.build_index();
  std::array<std::uint8_t, 32> h{};
  h.fill(0xAB);
  for (int i = 0; i < 3; ++i) {
    h[31] = static_cast<std::uint8_t>(i);
    ASSERT_NE(ks.find(h), nullptr);
    EXPECT_EQ(ks.find(h)->tenant, "t" + std::to_string(i));
  }
  h[31] = 7;
  EXPECT_EQ(ks.find(h), nullptr);
  h[31] = 0;
  h[0] = 0;
  EXPECT_EQ(ks.find(h), nullptr);
  EXPECT_EQ(KeySet{}.find(h), nullptr);
}

TEST(Authorization, BearerAndBasicForms) {
  auto key_of = [](const std::string& h) {
    const Credential c = parse_authorization(h);
    EXPECT_EQ(c.kind, Credential::Kind::key) << h << ": " << c.why;
    return c.key;
  };
  EXPECT_EQ(key_of("Bearer abc"), "abc");
  EXPECT_EQ(key_of("bearer abc"), "abc");  // the scheme is case-insensitive
  EXPECT_EQ(key_of("  BEARER \t abc  "), "abc");
  EXPECT_EQ(key_of("Basic " + b64("clshade:" + kAlice)), kAlice);
  EXPECT_EQ(key_of("Basic " + b64(":" + kAlice)), kAlice);               // any user name, also none
  EXPECT_EQ(key_of("Basic " + b64("u:pa:ss")), "pa:ss");                 // the password may hold ':'
  std::string unpadded = b64("u:abcd");
  while (unpadded.back() == '=') unpadded.pop_back();
  EXPECT_EQ(key_of("Basic " + unpadded), "abcd");
  EXPECT_EQ(parse_authorization("").kind, Credential::Kind::none);
  EXPECT_EQ(parse_authorization("   ").kind, Credential::Kind::none);
}

TEST(Authorization, MalformedFormsSayWhy) {
  auto why = [](const std::string& h) {
    const Credential c = parse_authorization(h);
    EXPECT_EQ(c.kind, Credential::Kind::malformed) << h;
    EXPECT_TRUE(c.key.empty());
    return std::string(c.why);
  };
  EXPECT_EQ(why("Bearer"), "empty Bearer token");
  EXPECT_EQ(why("Bearer    "), "empty Bearer token");
  EXPECT_EQ(why("Bearer a b"), "the Bearer token must be one word of visible ASCII");
  EXPECT_EQ(why("Bearer " + std::string(5000, 'k')), "the Bearer token is too long");
  EXPECT_EQ(why("Basic"), "empty Basic credentials");
  EXPECT_EQ(why("Basic !!!!"), "Basic credentials must be base64 of USER:KEY");
  EXPECT_EQ(why("Basic " + b64("u:k") + "="), "Basic credentials must be base64 of USER:KEY");  // wrong padding
  EXPECT_EQ(why("Basic QQ=A"), "Basic credentials must be base64 of USER:KEY");
  EXPECT_EQ(why("Basic QR=="), "Basic credentials must be base64 of USER:KEY");  // non-zero spare bits
  EXPECT_EQ(why("Basic " + b64("nocolon")), "Basic credentials must be USER:KEY (the key is the password)");
  EXPECT_EQ(why("Basic " + b64("user:")), "empty key in Basic credentials");
  EXPECT_EQ(why(kAlice), "unsupported Authorization scheme (use Bearer KEY, or Basic with the key as the password)");
  EXPECT_EQ(why("Digest username=x"), "unsupported Authorization scheme (use Bearer KEY, or Basic with the key as the password)");
}

TEST(Authenticator, AnonymousWithoutKeyFile) {
  Authenticator a(AuthOptions{});
  EXPECT_TRUE(a.anonymous());
  for (Access access : {Access::open, Access::key, Access::admin}) {
    const AuthResult r = a.check(access, "", false, "127.0.0.1", "/v1/jobs");
    EXPECT_TRUE(r.ok);
    EXPECT_EQ(r.principal.tenant, "anonymous");
    EXPECT_TRUE(r.principal.admin());
    EXPECT_TRUE(r.principal.anonymous);
  }
}

TEST(Authenticator, KeysRolesAndErrors) {
  Logged logged;
  Authenticator a(logged.options(temp_file("keys.json", three_keys())));
  EXPECT_FALSE(a.anonymous());
  // Open routes: nobody, whatever is sent.
  AuthResult r = a.check(Access::open, "Bearer wrong", false, "10.0.0.1", "/healthz");
  EXPECT_TRUE(r.ok);
  EXPECT_TRUE(r.principal.tenant.empty());
  EXPECT_FALSE(r.principal.admin());

  r = a.check(Access::key, "Bearer " + kAlice, false, "10.0.0.1", "/v1/jobs");
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(r.principal.tenant, "alice");
  EXPECT_FALSE(r.principal.admin());
  r = a.check(Access::key, "Basic " + b64("clshade:" + kBob), false, "10.0.0.1", "/v1/jobs");
  ASSERT_TRUE(r.ok);
  EXPECT_EQ(r.principal.tenant, "bob");
  r = a.check(Access::admin, "Bearer " + kRoot, false, "10.0.0.1", "/v1/tenants");
  ASSERT_TRUE(r.ok);
  EXPECT_TRUE(r.principal.admin());
  EXPECT_EQ(a.quotas("alice").concurrent_renders, 2u);
  EXPECT_EQ(a.quotas("bob").store_bytes, 1000u);

  r = a.check(Access::admin, "Bearer " + kAlice, false, "10.0.0.1", "/v1/tenants");
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.status, 403);
  EXPECT_EQ(r.code, "forbidden");

  r = a.check(Access::key, "", false, "10.0.0.1", "/v1/jobs");
  EXPECT_EQ(r.status, 401);
  ASSERT_EQ(r.headers.size(), 2u);
  EXPECT_EQ(r.headers[0], (std::pair<std::string, std::string>{"WWW-Authenticate", "Bearer realm=\"clshade\""}));
  EXPECT_EQ(r.headers[1].first, "WWW-Authenticate");
  EXPECT_EQ(r.headers[1].second.rfind("Basic ", 0), 0u);
  EXPECT_TRUE(logged.lines.size() == 1);  // only the load line: a missing key is not an attempt

  const std::string truncated = kAlice.substr(0, kAlice.size() - 1);
  for (const std::string& h : {"Bearer " + truncated, "Bearer " + kAlice + "x", std::string("Bearer "),
                               "Basic " + b64("u:" + truncated), std::string("Basic ###")}) {
    Authenticator fresh(logged.options(temp_file("keys.json", three_keys())));  // a throttle of its own
    r = fresh.check(Access::key, h, false, "10.0.0.2", "/v1/jobs");
    EXPECT_FALSE(r.ok) << h;
    EXPECT_EQ(r.status, 401) << h;
    EXPECT_EQ(r.code, "unauthorized");
    ASSERT_FALSE(r.headers.empty());
    EXPECT_EQ(r.headers[0].second, "Bearer realm=\"clshade\", error=\"invalid_token\"");
  }
  r = a.check(Access::key, "Bearer " + kAlice, true, "10.0.0.3", "/v1/jobs");  // two Authorization headers
  EXPECT_EQ(r.status, 401);
  EXPECT_EQ(r.message, "malformed Authorization header: more than one Authorization header");

  // Failed attempts are logged with the reason and the address, never with the key.
  ASSERT_GE(logged.lines.size(), 4u);
  bool saw_unknown = false;
  for (const std::string& l : logged.lines) {
    EXPECT_EQ(l.find(truncated), std::string::npos) << l;
    EXPECT_EQ(l.find(kAlice), std::string::npos) << l;
    EXPECT_EQ(l.find(to_hex(sha256_bytes(truncated))), std::string::npos) << l;
    const json j = json::parse(l);
    if (j["event"] == "auth_failed" && j["reason"] == "unknown_key") {
      saw_unknown = true;
      EXPECT_EQ(j["remote"], "10.0.0.2");
      EXPECT_EQ(j["route"], "/v1/jobs");
      EXPECT_TRUE(j["tenant"].is_null());
    }
  }
  EXPECT_TRUE(saw_unknown);
}

TEST(Authenticator, FailedAttemptsAreThrottledPerAddress) {
  Logged logged;
  Authenticator a(logged.options(temp_file("keys.json", three_keys())));  // burst 3 per 30 s
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < 3; ++i)
    EXPECT_EQ(a.check(Access::key, "Bearer guess" + std::to_string(i), false, "192.0.2.7", "/v1/jobs", t0).status, 401);
  // The bucket is empty: even a valid key from that address is not looked at.
  AuthResult r = a.check(Access::key, "Bearer " + kAlice, false, "192.0.2.7", "/v1/jobs", t0);
  EXPECT_EQ(r.status, 429);
  EXPECT_EQ(r.code, "too_many_failed_attempts");
  ASSERT_EQ(r.headers.size(), 1u);
  EXPECT_EQ(r.headers[0].first, "Retry-After");
  EXPECT_EQ(r.headers[0].second, "10");  // one attempt comes back every 30 s / 3
  // Other addresses are unaffected; open routes too.
  EXPECT_TRUE(a.check(Access::key, "Bearer " + kAlice, false, "192.0.2.8", "/v1/jobs", t0).ok);
  EXPECT_TRUE(a.check(Access::open, "", false, "192.0.2.7", "/healthz", t0).ok);
  // One IPv6 /64 is one unit.
  for (int i = 0; i < 3; ++i)
    a.check(Access::key, "Bearer guess", false, "2001:db8:1:2::" + std::to_string(i + 1), "/v1/jobs", t0);
  EXPECT_EQ(a.check(Access::key, "Bearer " + kAlice, false, "2001:db8:1:2:ffff::9", "/v1/jobs", t0).status, 429);
  EXPECT_TRUE(a.check(Access::key, "Bearer " + kAlice, false, "2001:db8:1:3::1", "/v1/jobs", t0).ok);
  // It refills: after 10 s one more try is allowed, after 30 s the whole burst.
  EXPECT_TRUE(a.check(Access::key, "Bearer " + kAlice, false, "192.0.2.7", "/v1/jobs", t0 + std::chrono::seconds(10)).ok);
  EXPECT_EQ(a.check(Access::key, "Bearer no", false, "192.0.2.7", "/v1/jobs", t0 + std::chrono::seconds(10)).status, 401);
  EXPECT_EQ(a.check(Access::key, "Bearer " + kAlice, false, "192.0.2.7", "/v1/jobs", t0 + std::chrono::seconds(11)).status,
            429);
  EXPECT_TRUE(a.check(Access::key, "Bearer " + kAlice, false, "192.0.2.7", "/v1/jobs", t0 + std::chrono::seconds(60)).ok);
  EXPECT_GE(a.failures("throttled"), 3u);
  EXPECT_GE(a.failures("unknown_key"), 7u);
}

// requests_per_minute = 60: a burst of 6 (a tenth of a minute), then one a second; per tenant.
TEST(TenantRateTest, BurstThenRefillPerTenant) {
  TenantRate r;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < 6; ++i) EXPECT_EQ(r.take("a", 60, t0), 0.0) << i;
  EXPECT_DOUBLE_EQ(r.take("a", 60, t0), 1.0);  // empty: one token comes in 1 s
  EXPECT_DOUBLE_EQ(r.take("a", 60, t0 + std::chrono::milliseconds(250)), 0.75);  // refused: nothing taken
  EXPECT_EQ(r.take("b", 60, t0), 0.0) << "another tenant has its own bucket";
  EXPECT_EQ(r.take("a", 60, t0 + std::chrono::seconds(1)), 0.0);
  EXPECT_GT(r.take("a", 60, t0 + std::chrono::seconds(1)), 0.0);
  EXPECT_EQ(r.take("a", 0, t0), 0.0) << "0: unlimited";
  EXPECT_EQ(r.take("c", 5, t0), 0.0) << "a burst of at least one";
  EXPECT_DOUBLE_EQ(r.take("c", 5, t0), 12.0);  // 5 a minute: one every 12 s
}

TEST(FailureThrottleTest, MemoryStaysBounded) {
  FailureThrottle t(2, 60, 100);
  const auto now = std::chrono::steady_clock::now();
  for (int i = 0; i < 10000; ++i) t.failed("10." + std::to_string(i / 65536) + "." + std::to_string(i / 256 % 256) + "." +
                                                std::to_string(i % 256), now);
  EXPECT_LE(t.tracked(), 100u);
  // Addresses whose bucket refilled are forgotten first.
  FailureThrottle u(2, 1, 16);
  for (int i = 0; i < 16; ++i) u.failed("10.1.0." + std::to_string(i), now);
  u.failed("10.2.0.1", now + std::chrono::seconds(5));
  EXPECT_EQ(u.tracked(), 1u);
}

TEST(Authenticator, ReloadSwapsKeysAndKeepsThemOnABadFile) {
  Logged logged;
  const std::string path = temp_file("rotate.json", three_keys());
  Authenticator a(logged.options(path));
  const std::string kNew = "alice-new-key-aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa";
  // Rotation step 1: old and new both valid.
  std::ofstream(path, std::ios::trunc) << json::array({{{"tenant", "alice"}, {"key", hashed(kAlice)}},
                                                       {{"tenant", "alice"}, {"key", hashed(kNew)}}})
                                              .dump();
  std::string error;
  ASSERT_TRUE(a.reload(&error)) << error;
  EXPECT_TRUE(a.check(Access::key, "Bearer " + kAlice, false, "10.9.0.1", "r").ok);
  EXPECT_TRUE(a.check(Access::key, "Bearer " + kNew, false, "10.9.0.1", "r").ok);
  EXPECT_FALSE(a.check(Access::key, "Bearer " + kBob, false, "10.9.0.2", "r").ok);  // bob's key is gone
  // A broken file keeps the keys and says why, in the log too.
  std::ofstream(path, std::ios::trunc) << "[{\"tenant\": \"alice\", \"key\": ";
  EXPECT_FALSE(a.reload(&error));
  EXPECT_EQ(error, "/: not valid JSON");
  EXPECT_TRUE(a.check(Access::key, "Bearer " + kNew, false, "10.9.0.1", "r").ok);
  EXPECT_EQ(a.state().last_error, "/: not valid JSON");
  const json last = json::parse(logged.lines.back());
  EXPECT_EQ(last["event"], "api_keys_not_loaded");
  EXPECT_EQ(last["kept_keys"], 2);
  // An empty key list would lock everybody out: refused the same way.
  std::ofstream(path, std::ios::trunc) << "[]";
  EXPECT_FALSE(a.reload(&error));
  EXPECT_EQ(error, "the file lists no keys");
  fs::remove(path);
  EXPECT_FALSE(a.reload(&error));
  EXPECT_EQ(error, "cannot open the file");
  EXPECT_TRUE(a.check(Access::key, "Bearer " + kNew, false, "10.9.0.1", "r").ok);
  // Step 2: the old key is removed.
  std::ofstream(path, std::ios::trunc) << json::array({{{"tenant", "alice"}, {"key", hashed(kNew)}}}).dump();
  ASSERT_TRUE(a.reload(&error));
  EXPECT_FALSE(a.check(Access::key, "Bearer " + kAlice, false, "10.9.0.3", "r").ok);
  EXPECT_TRUE(a.check(Access::key, "Bearer " + kNew, false, "10.9.0.1", "r").ok);
  EXPECT_EQ(a.state().keys, 1u);
  EXPECT_TRUE(a.state().last_error.empty());
}

TEST(Authenticator, StartsOnlyWithAUsableFile) {
  AuthOptions o;
  o.key_file = "/nonexistent/keys.json";
  o.log = [](const std::string&) {};
  EXPECT_THROW(Authenticator{o}, KeyFileError);
  o.key_file = temp_file("bad.json", R"([{"tenant": "a", "key": "plain"}])");
  try {
    Authenticator a(o);
    ADD_FAILURE();
  } catch (const KeyFileError& e) {
    EXPECT_NE(std::string(e.what()).find("/0/key:"), std::string::npos) << e.what();
  }
}

TEST(NewKeyTest, EntryMatchesTheKey) {
  const NewKey k = make_api_key("acme", Role::admin);
  EXPECT_EQ(k.key.size(), 64u);
  const KeySet ks = parse_key_file("[" + k.entry + "]");
  ASSERT_EQ(ks.keys.size(), 1u);
  EXPECT_EQ(ks.keys[0].hash, sha256_bytes(k.key));
  EXPECT_EQ(ks.keys[0].role, Role::admin);
  EXPECT_NE(make_api_key("acme", Role::user).key, k.key);
  EXPECT_THROW(make_api_key("../etc", Role::user), std::invalid_argument);
}

TEST(ProxyTrustTest, ForwardedForOnlyFromTrustedProxies) {
  const ProxyTrust none;
  EXPECT_EQ(none.client_address("10.0.0.5", "203.0.113.9"), "10.0.0.5");  // nothing trusted: the peer
  const ProxyTrust t("10.0.0.0/8, 127.0.0.1, fd00::/8");
  EXPECT_TRUE(t.trusted("10.200.3.4"));
  EXPECT_TRUE(t.trusted("::ffff:10.1.2.3"));  // v4-mapped
  EXPECT_FALSE(t.trusted("11.0.0.1"));
  EXPECT_TRUE(t.trusted("fd12::1"));
  EXPECT_FALSE(t.trusted("fe80::1"));
  EXPECT_EQ(t.client_address("10.0.0.5", ""), "10.0.0.5");
  EXPECT_EQ(t.client_address("10.0.0.5", "203.0.113.9"), "203.0.113.9");
  EXPECT_EQ(t.client_address("::ffff:10.0.0.5", "203.0.113.9"), "203.0.113.9");
  // A client may send any X-Forwarded-For; the proxy appends the real peer: the right-most
  // untrusted entry is the client.
  EXPECT_EQ(t.client_address("10.0.0.5", "1.1.1.1, 203.0.113.9"), "203.0.113.9");
  EXPECT_EQ(t.client_address("10.0.0.5", "1.1.1.1, 203.0.113.9, 10.0.0.7"), "203.0.113.9");
  EXPECT_EQ(t.client_address("10.0.0.5", "garbage, 203.0.113.9:4711"), "203.0.113.9");
  EXPECT_EQ(t.client_address("10.0.0.5", "[2001:db8::5]:443"), "2001:db8::5");
  EXPECT_EQ(t.client_address("10.0.0.5", "10.0.0.8,10.0.0.9"), "10.0.0.8");  // all trusted: the left-most
  EXPECT_EQ(t.client_address("10.0.0.5", "203.0.113.9, not-an-ip"), "10.0.0.5");  // a broken proxy: the peer
  // An untrusted peer's header is ignored.
  EXPECT_EQ(t.client_address("198.51.100.1", "203.0.113.9"), "198.51.100.1");
  EXPECT_THROW(ProxyTrust("10.0.0.0/33"), std::invalid_argument);
  EXPECT_THROW(ProxyTrust("example.com"), std::invalid_argument);
  EXPECT_THROW(ProxyTrust("10.0.0.0/"), std::invalid_argument);
}

TEST(ProxyTrustTest, ForwardedProtoOnlyFromTrustedProxies) {
  const ProxyTrust none;
  EXPECT_EQ(none.client_scheme("10.0.0.5", "https"), "http");  // nothing trusted: what we speak
  const ProxyTrust t("10.0.0.0/8");
  EXPECT_EQ(t.client_scheme("10.0.0.5", "https"), "https");
  EXPECT_EQ(t.client_scheme("10.0.0.5", " HTTPS "), "https");
  EXPECT_EQ(t.client_scheme("10.0.0.5", ""), "http");
  EXPECT_EQ(t.client_scheme("10.0.0.5", "gopher"), "http");
  EXPECT_EQ(t.client_scheme("10.0.0.5", "http, https"), "https");  // the right-most: our proxy's
  EXPECT_EQ(t.client_scheme("10.0.0.5", "https, http"), "http");
  EXPECT_EQ(t.client_scheme("198.51.100.1", "https"), "http");      // an untrusted peer's header
}

TEST(Loopback, OnlyLoopbackAddressesCount) {
  EXPECT_TRUE(is_loopback_host("127.0.0.1"));
  EXPECT_TRUE(is_loopback_host("127.1.2.3"));
  EXPECT_TRUE(is_loopback_host("::1"));
  EXPECT_TRUE(is_loopback_host("[::1]"));
  EXPECT_TRUE(is_loopback_host("localhost"));
  EXPECT_FALSE(is_loopback_host("0.0.0.0"));
  EXPECT_FALSE(is_loopback_host("::"));
  EXPECT_FALSE(is_loopback_host(""));
  EXPECT_FALSE(is_loopback_host("192.0.2.1"));
  EXPECT_FALSE(is_loopback_host("no-such-host.invalid"));
}
