// server/queue/redis.{h,cpp} without a server: the queue URL, the checked reply accessors, and a
// connection to a port where nothing listens (io errors, then the backoff refuses at once).
#include "server/queue/redis.h"

#include <chrono>

#include <gtest/gtest.h>

#include "tests/queue/redis_server.h"

namespace clshade::server {
namespace {

TEST(RedisUrl, AcceptsHostPortAndDatabase) {
  RedisEndpoint e = parse_redis_url("redis://127.0.0.1:6380/3");
  EXPECT_EQ(e.host, "127.0.0.1");
  EXPECT_EQ(e.port, 6380);
  EXPECT_EQ(e.db, 3);
  EXPECT_EQ(e.str(), "redis://127.0.0.1:6380/3");
  e = parse_redis_url("redis://clshade-redis");
  EXPECT_EQ(e.host, "clshade-redis");
  EXPECT_EQ(e.port, 6379);
  EXPECT_EQ(e.db, 0);
  e = parse_redis_url("redis://[::1]:7000/");
  EXPECT_EQ(e.host, "::1");
  EXPECT_EQ(e.port, 7000);
  EXPECT_EQ(e.str(), "redis://[::1]:7000/0");
}

TEST(RedisUrl, RefusesCredentialsOtherSchemesAndJunk) {
  auto message = [](const std::string& url) {
    try {
      parse_redis_url(url);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_NE(message("redis://:secret@host:6379").find("CLSHADE_QUEUE_PASSWORD"), std::string::npos);
  EXPECT_NE(message("redis://user:secret@host").find("credentials"), std::string::npos);
  EXPECT_NE(message("rediss://host:6379").find("TLS"), std::string::npos);
  EXPECT_NE(message("http://host:6379").find("scheme"), std::string::npos);
  for (const char* bad : {"redis://", "redis://:6379", "redis://host:", "redis://host:0", "redis://host:65536",
                          "redis://host:12ab", "redis://host/x", "redis://host/1?timeout=3", "redis://::1:6379",
                          "redis://[::1", "redis://ho st:1", "redis://host:6379/1234567"})
    EXPECT_NE(message(bad), "accepted") << bad;
}

TEST(RedisValue, AccessorsCheckTypeAndSize) {
  RedisValue s;
  s.type = RedisValue::Type::string;
  s.text = "x";
  EXPECT_EQ(s.string("t"), "x");
  EXPECT_THROW(s.as_integer("t"), RedisError);
  EXPECT_THROW(s.status("t"), RedisError);
  EXPECT_THROW(s.array("t", 0, 9), RedisError);
  RedisValue a;
  a.type = RedisValue::Type::array;
  a.items = {s, s, s};
  EXPECT_EQ(a.array("t", 3, 3).size(), 3u);
  try {
    a.array("XAUTOCLAIM", 2, 2);
    FAIL() << "size not checked";
  } catch (const RedisError& e) {
    EXPECT_EQ(e.kind(), RedisError::Kind::protocol);
    EXPECT_NE(std::string(e.what()).find("XAUTOCLAIM"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("array(3)"), std::string::npos);
  }
  RedisValue n;  // nil is not an empty string
  EXPECT_TRUE(n.is_nil());
  EXPECT_THROW(n.string("t"), RedisError);
  RedisValue err;
  err.type = RedisValue::Type::error;
  err.text = "NOSCRIPT No matching script";
  EXPECT_TRUE(err.is_error_code("NOSCRIPT"));
  EXPECT_FALSE(err.is_error_code("NOSCRIPTX"));
  EXPECT_FALSE(err.is_error_code("NOS"));
  EXPECT_THROW(err.string("t"), RedisError);
}

TEST(RedisConnection, UnreachableServerFailsFastWithBackoff) {
  RedisOptions o;
  o.endpoint = parse_redis_url("redis://127.0.0.1:" + std::to_string(test::free_loopback_port()));
  o.backoff_min_s = 0.3;
  o.backoff_max_s = 1;
  RedisConnection c(o);
  try {
    c.command({"PING"});
    FAIL() << "PING to a closed port succeeded";
  } catch (const RedisError& e) {
    EXPECT_EQ(e.kind(), RedisError::Kind::io);
    EXPECT_NE(std::string(e.what()).find(o.endpoint.str()), std::string::npos) << e.what();
  }
  // Inside the backoff the next command does not dial again: it fails at once and says when.
  const auto t0 = std::chrono::steady_clock::now();
  try {
    c.command({"PING"});
    FAIL();
  } catch (const RedisError& e) {
    EXPECT_NE(std::string(e.what()).find("next try in"), std::string::npos) << e.what();
  }
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(50));
  EXPECT_FALSE(c.connected());
  EXPECT_FALSE(c.ensure_connected());
  EXPECT_FALSE(c.last_error().empty());
}

}  // namespace
}  // namespace clshade::server
