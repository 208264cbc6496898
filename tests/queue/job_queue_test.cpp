// server/queue/job_queue.{h,cpp} against a real redis-server on loopback (tests/queue/redis_server.h:
// a free port, a temp folder, AOF on): submission, task hand-out, leases and takeover, counting
// that stays exact when a task runs twice, failures, cancel, assembly once, restarts of Redis.
#include "server/queue/job_queue.h"

#include <atomic>
#include <filesystem>
#include <random>
#include <set>
#include <thread>

#include <gtest/gtest.h>

#include "tests/queue/redis_server.h"

namespace clshade::server {
namespace {

QueueTask assembly_of(const std::string& job) {
  QueueTask t;
  t.kind = QueueTask::Kind::assemble;
  t.job = job;
  t.tenant = "acme";
  return t;
}

std::string new_id() {
  static std::mt19937_64 rng{std::random_device{}()};
  static const char* hex = "0123456789abcdef";
  std::string id = "job-";
  for (int i = 0; i < 32; ++i) id += hex[rng() & 15];
  return id;
}

class QueueTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (test::find_redis_server().empty())
      GTEST_FAIL() << "redis-server not found (Debian redis-server; scripts/install-deps.sh installs it)";
    dir_ = std::filesystem::temp_directory_path() / ("clshade-queue-test-" + std::to_string(::getpid()) + "-" +
                                                      std::to_string(counter_++));
    std::filesystem::remove_all(dir_);
    redis_ = std::make_unique<test::RedisServerProcess>(dir_.string());
    ASSERT_TRUE(redis_->start()) << "redis-server did not start (log: " << dir_ << "/redis.log)";
    redis_->keep_port();
  }
  void TearDown() override {
    redis_.reset();
    std::filesystem::remove_all(dir_);
  }
  QueueOptions options(double lease_s = 30, int task_frames = 1) {
    QueueOptions o;
    o.redis = redis_->options();
    o.prefix = "t";
    o.replica = "test-replica";
    o.lease_s = lease_s;
    o.task_frames = task_frames;
    return o;
  }
  NewJob job(int frames) {
    NewJob j;
    j.id = new_id();
    j.frames_total = frames;
    j.tenant = "acme";
    j.outputs = {{"channels", {"rgba"}}};
    return j;
  }
  long long xlen(RedisJobQueue& q) {
    RedisConnection c(redis_->options());
    return c.checked({"XLEN", q.tasks_key()}).as_integer("XLEN");
  }

  static inline int counter_ = 0;
  std::filesystem::path dir_;
  std::unique_ptr<test::RedisServerProcess> redis_;
};

TEST_F(QueueTest, SubmitStoresTheJobAndOneTaskPerFrameRange) {
  RedisJobQueue q(options(30, 3));
  const NewJob j = job(10);
  ASSERT_EQ(q.submit(j), RedisJobQueue::SubmitResult::ok);
  const auto got = q.get(j.id);
  ASSERT_TRUE(got);
  EXPECT_EQ(got->state, "queued");
  EXPECT_EQ(got->frames_total, 10);
  EXPECT_EQ(got->frames_done, 0);
  EXPECT_EQ(got->tasks_total, 4);  // 3 + 3 + 3 + 1
  EXPECT_EQ(got->tenant, "acme");
  EXPECT_EQ(got->outputs, j.outputs);
  EXPECT_GT(got->created_ms, 1600000000000LL);
  EXPECT_EQ(xlen(q), 4);
  EXPECT_EQ(q.base(), "clshade:t:");
  EXPECT_FALSE(q.get(new_id()));
  ASSERT_EQ(q.list().size(), 1u);

  QueueRunner r(q, 0);
  std::vector<std::pair<int, int>> ranges;
  while (auto t = r.next(0.1)) {
    EXPECT_EQ(t->job, j.id);
    EXPECT_EQ(t->tenant, "acme");
    ranges.emplace_back(t->first, t->count);
  }
  EXPECT_EQ(ranges, (std::vector<std::pair<int, int>>{{0, 3}, {3, 3}, {6, 3}, {9, 1}}));
}

TEST_F(QueueTest, RunnerLifecycleCountsFramesAndAssemblesOnce) {
  RedisJobQueue q(options());
  const NewJob j = job(4);
  ASSERT_EQ(q.submit(j), RedisJobQueue::SubmitResult::ok);
  QueueRunner r(q, 0);
  int assembles = 0;
  for (int i = 0; i < 4; ++i) {
    auto t = r.next(1);
    ASSERT_TRUE(t);
    const auto b = r.begin(*t);
    ASSERT_TRUE(b.run);
    EXPECT_EQ(b.frames_total, 4);
    EXPECT_EQ(b.outputs, j.outputs);
    EXPECT_EQ(q.get(j.id)->state, "running");
    const auto s = r.stored(*t, 10.0, {{"raster", 2.0}, {"shade", 3.5}, {"resolve+shade", 0.5}, {"bad name!", 1.0}});
    EXPECT_EQ(s.frames_done, i + 1);
    assembles += s.assemble;
    if (s.assemble) {
      EXPECT_EQ(i, 3);
    }
  }
  EXPECT_EQ(assembles, 1);
  EXPECT_EQ(xlen(q), 0);  // acknowledged entries are deleted
  const QueueTask asm_task = assembly_of(j.id);
  EXPECT_EQ(r.assembled(asm_task), "done");
  EXPECT_EQ(r.assembled(asm_task), "done");  // idempotent
  const auto got = q.get(j.id);
  EXPECT_EQ(got->state, "done");
  EXPECT_EQ(got->frames_done, 4);
  EXPECT_GE(got->finished_ms, got->started_ms);
  EXPECT_DOUBLE_EQ(got->timings.value("raster", 0.0), 8.0);
  EXPECT_DOUBLE_EQ(got->timings.value("shade", 0.0), 14.0);
  EXPECT_DOUBLE_EQ(got->timings.value("resolve+shade", 0.0), 2.0);  // the OpenCL backend's fused phase
  EXPECT_FALSE(got->timings.contains("bad name!"));
  ASSERT_EQ(got->replicas.count("test-replica"), 1u);
  EXPECT_EQ(got->replicas.at("test-replica").frames, 4);
  EXPECT_DOUBLE_EQ(got->replicas.at("test-replica").ms, 40.0);
  EXPECT_FALSE(r.next(0.1));
}

TEST_F(QueueTest, ExpiredLeaseIsTakenOverAndFramesCountOnce) {
  RedisJobQueue q(options(0.3));
  const NewJob j = job(1);
  ASSERT_EQ(q.submit(j), RedisJobQueue::SubmitResult::ok);
  QueueRunner a(q, 0), b(q, 1);
  const auto ta = a.next(1);
  ASSERT_TRUE(ta);
  EXPECT_FALSE(ta->reclaimed);
  EXPECT_FALSE(b.next(0.1)) << "taken over before the lease ran out";
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  const auto tb = b.next(1);
  ASSERT_TRUE(tb);
  EXPECT_TRUE(tb->reclaimed);
  EXPECT_EQ(tb->entry, ta->entry);
  EXPECT_EQ(tb->deliveries, 2);
  // Both finish the frame (a was slow, not dead): counted once, assembled once.
  const auto sb = b.stored(*tb, 1, {});
  const auto sa = a.stored(*ta, 1, {});
  EXPECT_TRUE(sb.assemble);
  EXPECT_FALSE(sa.assemble);
  const auto got = q.get(j.id);
  EXPECT_EQ(got->frames_done, 1);
  EXPECT_EQ(got->reclaimed, 1);
  EXPECT_EQ(b.reclaims(), 1u);
}

TEST_F(QueueTest, RenewKeepsALiveRunnersTask) {
  RedisJobQueue q(options(0.4));
  ASSERT_EQ(q.submit(job(1)), RedisJobQueue::SubmitResult::ok);
  QueueRunner a(q, 0), b(q, 1);
  const auto ta = a.next(1);
  ASSERT_TRUE(ta);
  for (int i = 0; i < 6; ++i) {  // 1.2 s of work, three times the lease, renewed every 0.2 s
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    a.renew(*ta);
    EXPECT_FALSE(b.next(0.01)) << "taken over although renewed";
  }
}

TEST_F(QueueTest, DeliveryCountGrowsWithEachTakeover) {
  RedisJobQueue q(options(0.2));
  ASSERT_EQ(q.submit(job(1)), RedisJobQueue::SubmitResult::ok);
  QueueRunner a(q, 0), b(q, 1), c(q, 2);
  ASSERT_TRUE(a.next(1));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto tb = b.next(1);
  ASSERT_TRUE(tb);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto tc = c.next(1);
  ASSERT_TRUE(tc);
  EXPECT_EQ(tc->deliveries, 3);
}

TEST_F(QueueTest, RestartedConsumerResumesItsOwnTasksWithoutWaitingForTheLease) {
  RedisJobQueue q(options(600));
  const NewJob j = job(2);
  ASSERT_EQ(q.submit(j), RedisJobQueue::SubmitResult::ok);
  std::string entry;
  {
    QueueRunner dead(q, 7);  // takes a task, then "dies" without acknowledging it
    const auto t = dead.next(1);
    ASSERT_TRUE(t);
    entry = t->entry;
  }
  QueueRunner again(q, 7);  // same replica name and index: same consumer
  const auto t = again.next(1);
  ASSERT_TRUE(t);
  EXPECT_EQ(t->entry, entry);
  EXPECT_EQ(t->deliveries, 2);
}

TEST_F(QueueTest, SameFailureMaxAttemptsTimesFailsTheJob) {
  QueueOptions o = options();
  o.max_attempts = 3;
  RedisJobQueue q(o);
  const NewJob j = job(1);
  ASSERT_EQ(q.submit(j), RedisJobQueue::SubmitResult::ok);
  QueueRunner r(q, 0);
  // Other codes in between do not add up with this one.
  const char* codes[] = {"worker_crashed", "render_timeout", "worker_crashed", "render_timeout", "worker_crashed"};
  for (int i = 0; i < 5; ++i) {
    const auto t = r.next(1);
    ASSERT_TRUE(t) << "attempt " << i;
    EXPECT_EQ(t->attempt, i + 1) << i;
    const bool failed = r.failed(*t, codes[i], "frame 0 crashed", false);
    EXPECT_EQ(failed, i == 4) << i;
  }
  const auto got = q.get(j.id);
  EXPECT_EQ(got->state, "failed");
  EXPECT_EQ(got->error, (nlohmann::json{{"error", "worker_crashed"}, {"message", "frame 0 crashed"}}));
  EXPECT_GT(got->finished_ms, 0);
  EXPECT_FALSE(r.next(0.1)) << "a failed job's task came back";
  EXPECT_EQ(xlen(q), 0);
}

TEST_F(QueueTest, PermanentFailureFailsAtOnceAndDropsTheOtherTasks) {
  RedisJobQueue q(options());
  const NewJob j = job(3);
  ASSERT_EQ(q.submit(j), RedisJobQueue::SubmitResult::ok);
  QueueRunner r(q, 0);
  const auto t = r.next(1);
  ASSERT_TRUE(t);
  EXPECT_TRUE(r.failed(*t, "invalid_request", "frame 0: /cameras/0: bad", true));
  for (int i = 0; i < 2; ++i) {
    const auto rest = r.next(1);
    ASSERT_TRUE(rest);
    const auto b = r.begin(*rest);
    EXPECT_FALSE(b.run);
    EXPECT_EQ(b.state, "failed");
  }
  EXPECT_EQ(xlen(q), 0);
}

TEST_F(QueueTest, CancelDropsQueuedTasksAndIsVisibleToRunners) {
  RedisJobQueue q(options());
  const NewJob j = job(5);
  ASSERT_EQ(q.submit(j), RedisJobQueue::SubmitResult::ok);
  QueueRunner r(q, 0);
  const auto running = r.next(1);
  ASSERT_TRUE(running);
  ASSERT_TRUE(r.begin(*running).run);
  const auto c = q.cancel(j.id);
  ASSERT_TRUE(c);
  EXPECT_EQ(c->state, "cancelled");
  EXPECT_EQ(r.job_state(j.id), "cancelled");  // what a rendering runner polls
  EXPECT_TRUE(r.stored(*running, 1, {}).ignored);
  int dropped = 0;
  while (auto t = r.next(0.1)) {
    EXPECT_FALSE(r.begin(*t).run);
    ++dropped;
  }
  EXPECT_EQ(dropped, 4);
  EXPECT_EQ(xlen(q), 0);
  EXPECT_EQ(q.cancel(j.id)->state, "cancelled");  // again: unchanged
  EXPECT_FALSE(q.cancel(new_id()));
  EXPECT_EQ(q.get(j.id)->frames_done, 0);
}

TEST_F(QueueTest, ReleaseGivesTheTaskToAnotherRunnerAtOnce) {
  RedisJobQueue q(options(600));
  ASSERT_EQ(q.submit(job(1)), RedisJobQueue::SubmitResult::ok);
  QueueRunner a(q, 0), b(q, 1);
  const auto t = a.next(1);
  ASSERT_TRUE(t);
  a.release(*t);
  const auto tb = b.next(1);
  ASSERT_TRUE(tb);
  EXPECT_NE(tb->entry, t->entry);
  EXPECT_EQ(tb->first, 0);
  EXPECT_EQ(tb->attempt, 1);
  EXPECT_FALSE(tb->reclaimed);
}

TEST_F(QueueTest, AssemblyOfADeadRunnerIsTakenOverAfterTheLease) {
  RedisJobQueue q(options(0.3));
  const NewJob j = job(1);
  ASSERT_EQ(q.submit(j), RedisJobQueue::SubmitResult::ok);
  QueueRunner a(q, 0), b(q, 1);
  const auto t = a.next(1);
  ASSERT_TRUE(t);
  ASSERT_TRUE(a.stored(*t, 1, {}).assemble);  // a stored the last frame, then died before assembling
  EXPECT_FALSE(b.next(0.05));
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  const auto tb = b.next(1);
  ASSERT_TRUE(tb);
  EXPECT_EQ(tb->kind, QueueTask::Kind::assemble);
  EXPECT_EQ(tb->job, j.id);
  const auto begin = b.begin(*tb);
  ASSERT_TRUE(begin.run);
  EXPECT_EQ(begin.outputs, j.outputs);
  EXPECT_EQ(b.assembled(*tb), "done");
  EXPECT_EQ(q.get(j.id)->state, "done");
  std::this_thread::sleep_for(std::chrono::milliseconds(400));
  EXPECT_FALSE(b.next(0.05)) << "a finished assembly came back";
}

TEST_F(QueueTest, FailedAssemblyIsRetriedThenFailsTheJob) {
  QueueOptions o = options(30);
  o.max_attempts = 2;
  RedisJobQueue q(o);
  const NewJob j = job(1);
  ASSERT_EQ(q.submit(j), RedisJobQueue::SubmitResult::ok);
  QueueRunner r(q, 0);
  const auto t = r.next(1);
  ASSERT_TRUE(r.stored(*t, 1, {}).assemble);
  const QueueTask a = assembly_of(j.id);
  EXPECT_FALSE(r.failed(a, "internal_error", "disk full", false));
  const auto again = r.next(1);  // retried at once, not after the lease
  ASSERT_TRUE(again);
  EXPECT_EQ(again->kind, QueueTask::Kind::assemble);
  EXPECT_TRUE(r.failed(*again, "internal_error", "disk full", false));
  EXPECT_EQ(q.get(j.id)->state, "failed");
}

TEST_F(QueueTest, AdmissionCountsUnfinishedJobsOfEveryReplica) {
  QueueOptions o = options();
  o.max_active_jobs = 2;
  RedisJobQueue q(o), other(o);  // two replicas
  const NewJob a = job(1), b = job(1), c = job(1);
  EXPECT_EQ(q.submit(a), RedisJobQueue::SubmitResult::ok);
  EXPECT_EQ(other.submit(b), RedisJobQueue::SubmitResult::ok);
  EXPECT_EQ(q.submit(c), RedisJobQueue::SubmitResult::full);
  EXPECT_FALSE(q.get(c.id)) << "a refused job left its hash behind";
  EXPECT_EQ(xlen(q), 2);
  q.cancel(a.id);
  EXPECT_EQ(q.submit(c), RedisJobQueue::SubmitResult::ok);
}

TEST_F(QueueTest, PrefixesKeepDeploymentsApart) {
  QueueOptions oa = options(), ob = options();
  ob.prefix = "other";
  RedisJobQueue qa(oa), qb(ob);
  const NewJob j = job(2);
  ASSERT_EQ(qa.submit(j), RedisJobQueue::SubmitResult::ok);
  EXPECT_FALSE(qb.get(j.id));
  EXPECT_TRUE(qb.list().empty());
  QueueRunner rb(qb, 0);
  EXPECT_FALSE(rb.next(0.1));
  RedisConnection c(redis_->options());
  const auto keys = c.checked({"KEYS", "*"}).array("KEYS", 0, 100);
  for (const auto& k : keys) EXPECT_EQ(k.string("key").rfind("clshade:", 0), 0u) << k.text;
}

TEST_F(QueueTest, MalformedEntriesAreDroppedNotLoopedOn) {
  RedisJobQueue q(options());
  RedisConnection c(redis_->options());
  c.checked({"XADD", q.tasks_key(), "*", "job", "not-a-job", "first", "0", "count", "1"});
  c.checked({"XADD", q.tasks_key(), "*", "job", new_id(), "first", "-4", "count", "1"});
  c.checked({"XADD", q.tasks_key(), "*", "junk", "x"});
  const NewJob j = job(1);
  ASSERT_EQ(q.submit(j), RedisJobQueue::SubmitResult::ok);
  QueueRunner r(q, 0);
  std::optional<QueueTask> t;
  for (int i = 0; i < 5 && !t; ++i) t = r.next(0.2);
  ASSERT_TRUE(t);
  EXPECT_EQ(t->job, j.id);
  EXPECT_EQ(xlen(q), 1);  // only the good one is left (pending)
}

TEST_F(QueueTest, RedisDownMeansFastErrorsThenRecovery) {
  RedisJobQueue q(options());
  redis_->stop();
  const auto t0 = std::chrono::steady_clock::now();
  try {
    q.submit(job(1));
    FAIL() << "submit succeeded with Redis down";
  } catch (const RedisError& e) {
    EXPECT_EQ(e.kind(), RedisError::Kind::io);
  }
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(3));
  QueueHealth health(q);
  health.start();
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_FALSE(health.status().up);
  EXPECT_NE(health.status().reason.find("unreachable"), std::string::npos) << health.status().reason;
  ASSERT_TRUE(redis_->start());
  std::optional<RedisJobQueue::SubmitResult> ok;
  for (int i = 0; i < 40 && !ok; ++i) {  // the backoff lets a connection redial within a second
    try {
      ok = q.submit(job(1));
    } catch (const RedisError&) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }
  ASSERT_TRUE(ok);
  EXPECT_EQ(*ok, RedisJobQueue::SubmitResult::ok);
  for (int i = 0; i < 30 && !health.status().up; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_TRUE(health.status().up) << health.status().reason;
  EXPECT_EQ(health.status().jobs_active, 1);
  EXPECT_EQ(health.status().tasks_waiting, 1);
}

TEST_F(QueueTest, KillNineOfRedisLosesNothingAcknowledged) {
  RedisJobQueue q(options(30, 2));
  const NewJob j = job(6);
  ASSERT_EQ(q.submit(j), RedisJobQueue::SubmitResult::ok);
  QueueRunner r(q, 0);
  auto t = r.next(1);
  ASSERT_TRUE(t);
  ASSERT_TRUE(r.begin(*t).run);
  r.stored(*t, 1, {});
  const auto held = r.next(1);  // taken, not acknowledged when Redis dies
  ASSERT_TRUE(held);
  redis_->kill9();
  EXPECT_THROW(r.stored(*held, 1, {}), RedisError);
  ASSERT_TRUE(redis_->start());  // same folder: the AOF is replayed
  // The runner redials after its backoff; the acknowledgement that failed is simply sent again.
  std::optional<QueueRunner::Stored> s;
  for (int i = 0; i < 40 && !s; ++i) {
    try {
      s = r.stored(*held, 1, {});
    } catch (const RedisError&) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }
  ASSERT_TRUE(s);
  EXPECT_EQ(s->frames_done, 4);
  const auto last = r.next(1);
  ASSERT_TRUE(last);
  EXPECT_EQ(last->first, 4);
  EXPECT_TRUE(r.stored(*last, 1, {}).assemble);
  EXPECT_EQ(q.get(j.id)->frames_done, 6);
}

TEST_F(QueueTest, LostGroupIsCreatedAgain) {
  RedisJobQueue q(options());
  QueueRunner r(q, 0);
  EXPECT_FALSE(r.next(0.05));
  RedisConnection c(redis_->options());
  c.checked({"FLUSHALL"});  // a Redis that came back without its data
  const NewJob j = job(1);
  ASSERT_EQ(q.submit(j), RedisJobQueue::SubmitResult::ok);  // MKSTREAM by XADD: stream without group
  const auto t = r.next(1);
  ASSERT_TRUE(t);
  EXPECT_EQ(t->job, j.id);
}

TEST_F(QueueTest, ManyRunnersRenderEveryFrameExactlyOnceInTheCount) {
  RedisJobQueue q(options(30, 2));
  const NewJob j = job(40);
  ASSERT_EQ(q.submit(j), RedisJobQueue::SubmitResult::ok);
  std::atomic<int> assembles{0}, tasks{0};
  std::vector<std::thread> threads;
  for (int i = 0; i < 6; ++i)
    threads.emplace_back([&, i] {
      QueueRunner r(q, i);
      while (auto t = r.next(0.2)) {
        if (!r.begin(*t).run) continue;
        ++tasks;
        if (r.stored(*t, 1, {}).assemble) ++assembles;
      }
    });
  for (auto& t : threads) t.join();
  EXPECT_EQ(tasks, 20);
  EXPECT_EQ(assembles, 1);
  EXPECT_EQ(q.get(j.id)->frames_done, 40);
}

class QueueAuthTest : public QueueTest {};

TEST_F(QueueAuthTest, PasswordIsSentAndAWrongOneIsAClearError) {
  const std::string dir = dir_.string() + "-auth";
  test::RedisServerProcess secured(dir, {"--requirepass", "s3cret"});
  ASSERT_TRUE(secured.start());
  RedisOptions o = secured.options();
  {
    RedisConnection none(o);
    const RedisValue v = none.command({"PING"});
    EXPECT_TRUE(v.is_error_code("NOAUTH")) << v.describe();
  }
  o.password = "s3cret";
  RedisConnection good(o);
  EXPECT_EQ(good.command({"PING"}).text, "PONG");
  o.password = "wrong";
  RedisConnection bad(o);
  try {
    bad.command({"PING"});
    FAIL() << "a wrong password was accepted";
  } catch (const RedisError& e) {
    EXPECT_EQ(e.kind(), RedisError::Kind::io);
    EXPECT_NE(std::string(e.what()).find("AUTH"), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).find("wrong"), std::string::npos) << "the password is in the message";
  }
  secured.kill9();
  std::filesystem::remove_all(dir);
}

TEST(QueueOptionsTest, ValidationNamesTheFlag) {
  QueueOptions o;
  o.replica = "r";
  EXPECT_NO_THROW(validate_queue_options(o));
  o.prefix = "a b";
  EXPECT_THROW(validate_queue_options(o), std::invalid_argument);
  o.prefix = "prod-1.eu_west";
  EXPECT_NO_THROW(validate_queue_options(o));
  o.task_frames = 0;
  EXPECT_THROW(validate_queue_options(o), std::invalid_argument);
  o.task_frames = 1;
  o.replica = "has space";
  EXPECT_THROW(validate_queue_options(o), std::invalid_argument);
}

}  // namespace
}  // namespace clshade::server
