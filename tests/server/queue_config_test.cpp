// The --queue configuration of clshade-server (server/config.cpp): the URL checked with the flag's
// name, the password only from a file or the environment, derived defaults (lease, replica name),
// and the job view's queue-only fields (server/jobs/jobs.cpp). No Redis needed.
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <unistd.h>

#include "server/config.h"
#include "server/jobs/jobs.h"

using namespace clshade::server;

namespace {

ServerConfig finalized(const std::vector<std::string>& args) {
  ServerConfig c = parse_server_config(args, nullptr);
  finalize_server_config(c);
  return c;
}

std::string error_of(const std::vector<std::string>& args) {
  try {
    finalized(args);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

std::string temp_file(const std::string& name, const std::string& text) {
  const std::string path = std::filesystem::temp_directory_path().string() + "/clshade-" + name + "-" +
                           std::to_string(::getpid());
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

}  // namespace

TEST(QueueConfig, WithoutQueueNothingChanges) {
  const ServerConfig c = finalized({});
  EXPECT_TRUE(c.queue.empty());
  EXPECT_EQ(c.queue_lease_s, 0);  // no derived queue settings without --queue
  EXPECT_TRUE(c.replica_name.empty());
}

TEST(QueueConfig, DerivedDefaults) {
  ::unsetenv("CLSHADE_QUEUE_PASSWORD");
  const ServerConfig c = finalized({"--queue", "redis://127.0.0.1:6380/2", "--render-timeout-s", "20"});
  EXPECT_DOUBLE_EQ(c.queue_lease_s, 60);  // 3 x the render timeout
  EXPECT_EQ(c.queue_max_attempts, 3);
  EXPECT_EQ(c.queue_task_frames, 4);
  EXPECT_TRUE(c.queue_consume);
  EXPECT_NE(c.replica_name.find(":" + std::to_string(::getpid())), std::string::npos) << c.replica_name;
  EXPECT_TRUE(c.queue_password.empty());
}

TEST(QueueConfig, BadUrlsNameTheFlag) {
  EXPECT_NE(error_of({"--queue", "http://x:1"}).find("--queue: "), std::string::npos);
  const std::string creds = error_of({"--queue", "redis://user:secret@host:6379"});
  EXPECT_NE(creds.find("--queue: "), std::string::npos) << creds;
  EXPECT_NE(creds.find("CLSHADE_QUEUE_PASSWORD"), std::string::npos) << creds;
  EXPECT_NE(error_of({"--queue", "redis://host:99999"}).find("--queue"), std::string::npos);
  EXPECT_NE(error_of({"--queue", "redis://h:1", "--queue-lease-s", "0.01"}).find("--queue-lease-s"), std::string::npos);
}

TEST(QueueConfig, PasswordFromFileOrEnvironmentOnly) {
  // There is no flag for the password itself: it would show in process lists.
  EXPECT_THROW(parse_server_config({"--queue-password", "x"}, nullptr), std::invalid_argument);
  const std::string file = temp_file("pw", "s3cret\n");
  ServerConfig c = finalized({"--queue", "redis://h:1", "--queue-password-file", file});
  EXPECT_EQ(c.queue_password, "s3cret");  // the line end is not part of it
  ::setenv("CLSHADE_QUEUE_PASSWORD", "from-env", 1);
  c = finalized({"--queue", "redis://h:1"});
  EXPECT_EQ(c.queue_password, "from-env");
  c = finalized({"--queue", "redis://h:1", "--queue-password-file", file});
  EXPECT_EQ(c.queue_password, "s3cret");  // the file wins
  ::unsetenv("CLSHADE_QUEUE_PASSWORD");
  EXPECT_NE(error_of({"--queue", "redis://h:1", "--queue-password-file", file + ".missing"})
                .find("--queue-password-file: cannot read"),
            std::string::npos);
  const std::string empty = temp_file("pw-empty", "\n");
  EXPECT_NE(error_of({"--queue", "redis://h:1", "--queue-password-file", empty}).find("is empty"), std::string::npos);
  std::filesystem::remove(file);
  std::filesystem::remove(empty);
}

TEST(QueueConfig, EnvironmentNamesFollowTheFlags) {
  ::setenv("CLSHADE_QUEUE", "redis://10.0.0.5:6379/1", 1);
  ::setenv("CLSHADE_REPLICA_NAME", "pod-7", 1);
  const ServerConfig c = finalized({});
  ::unsetenv("CLSHADE_QUEUE");
  ::unsetenv("CLSHADE_REPLICA_NAME");
  EXPECT_EQ(c.queue, "redis://10.0.0.5:6379/1");
  EXPECT_EQ(c.replica_name, "pod-7");
  const std::string help = server_config_help();
  for (const char* name : {"CLSHADE_QUEUE,", "CLSHADE_QUEUE_PREFIX", "CLSHADE_QUEUE_LEASE_S", "CLSHADE_QUEUE_CONSUME"})
    EXPECT_NE(help.find(name), std::string::npos) << name;
}

TEST(QueueConfig, JobViewShowsPlacementOnlyWithTheQueue) {
  JobRecord r;
  r.id = "job-" + std::string(32, 'a');
  EXPECT_FALSE(r.to_json().contains("replicas"));  // the on-disk queue: as before
  r.replicas = {{"a", {{"frames", 3}, {"ms", 12.5}}}};
  r.tasks_reclaimed = 1;
  const auto j = r.to_json();
  EXPECT_EQ(j["replicas"]["a"]["frames"], 3);
  EXPECT_EQ(j["tasks_reclaimed"], 1);
}
