// auth_bench: the cost of the per-request key check (Authenticator::check) by key-file size and
// credential form, in ns of thread CPU time per call: median of 9 runs of N calls on one thread, and the throughput
// of T threads checking at once (wall clock) (the lock around the key set is shared by every request);
// then the requests_per_minute bucket (TenantRate::take) every keyed request also passes.
//   auth_bench [--calls N] [--threads T]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include <time.h>
#include <unistd.h>

#include "server/http/auth.h"

using namespace clshade::server;
using Clock = std::chrono::steady_clock;

namespace {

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

std::string key_of(int i) {
  char buf[80];
  std::snprintf(buf, sizeof buf, "%064x", i * 2654435761u);
  return buf;
}

std::string write_keys(int n) {
  const std::string path = std::filesystem::temp_directory_path() / ("clshade-auth-bench-" + std::to_string(::getpid()) + ".json");
  std::ofstream out(path, std::ios::trunc);
  out << "[";
  for (int i = 0; i < n; ++i)
    out << (i ? "," : "") << "{\"tenant\":\"t" << i % 50 << "\",\"key\":\"sha256:" << to_hex(sha256_bytes(key_of(i)))
        << "\"}";
  out << "]";
  return path;
}

// CPU time of this thread: on a shared machine wall time mostly measures the neighbours.
double thread_cpu_ns() {
  timespec ts{};
  ::clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return double(ts.tv_sec) * 1e9 + double(ts.tv_nsec);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  int calls = 200000, threads = 4;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--calls")) calls = std::atoi(argv[i + 1]);
    if (!std::strcmp(argv[i], "--threads")) threads = std::atoi(argv[i + 1]);
  }
  std::printf("%-10s %-22s %12s %14s\n", "keys", "credential", "ns/check", "checks/s");
  std::printf("(ns/check: CPU time of one thread, median of 9 runs; checks/s: %d threads at once, wall clock)\n", threads);
  for (int n : {1, 10, 100, 1000, 10000}) {
    const std::string path = write_keys(n);
    AuthOptions o;
    o.key_file = path;
    o.fail_burst = 1 << 30;  // the unknown-key rows must not be throttled
    o.log = [](const std::string&) {};
    Authenticator auth(o);
    std::filesystem::remove(path);
    const std::string last = key_of(n - 1);  // the last entry: the scan's worst case for a hit
    const std::pair<const char*, std::string> forms[] = {
        {"Bearer (valid)", "Bearer " + last},
        {"Basic (valid)", "Basic " + b64("clshade:" + last)},
        {"Bearer (unknown key)", "Bearer " + key_of(n + 7)},
    };
    for (const auto& [name, header] : forms) {
      std::vector<double> runs;
      const int per_run = std::max(1000, calls / std::max(1, n / 10));
      for (int r = 0; r < 9; ++r) {
        const double t0 = thread_cpu_ns();
        for (int i = 0; i < per_run; ++i)
          if (auth.check(Access::key, header, false, "10.0.0.1", "/v1/jobs").status == 500) std::abort();
        runs.push_back((thread_cpu_ns() - t0) / per_run);
      }
      // Throughput with several threads (the key-set lock and the thread-local digest context).
      const auto t0 = Clock::now();
      std::vector<std::thread> pool;
      for (int t = 0; t < threads; ++t)
        pool.emplace_back([&] {
          for (int i = 0; i < per_run; ++i) auth.check(Access::key, header, false, "10.0.0.1", "/v1/jobs");
        });
      for (auto& t : pool) t.join();
      const double s = std::chrono::duration<double>(Clock::now() - t0).count();
      std::printf("%-10d %-22s %12.0f %14.0f\n", n, name, median(runs), threads * double(per_run) / s);
    }
  }
  // The requests_per_minute quota: one bucket per tenant under one lock (50 tenants, as above).
  {
    TenantRate rate;
    std::vector<std::string> tenants;
    for (int i = 0; i < 50; ++i) tenants.push_back("t" + std::to_string(i));
    std::vector<double> runs;
    for (int r = 0; r < 9; ++r) {
      const double t0 = thread_cpu_ns();
      for (int i = 0; i < calls; ++i)
        if (rate.take(tenants[static_cast<std::size_t>(i % 50)], 1000000000ull, Clock::now()) < 0) std::abort();
      runs.push_back((thread_cpu_ns() - t0) / calls);
    }
    const auto t0 = Clock::now();
    std::vector<std::thread> pool;
    for (int t = 0; t < threads; ++t)
      pool.emplace_back([&] {
        for (int i = 0; i < calls; ++i) rate.take(tenants[static_cast<std::size_t>(i % 50)], 1000000000ull, Clock::now());
      });
    for (auto& t : pool) t.join();
    const double s = std::chrono::duration<double>(Clock::now() - t0).count();
    std::printf("%-10s %-22s %12.0f %14.0f\n", "50 tenants", "requests_per_minute", median(runs),
                threads * double(calls) / s);
  }
  return 0;
}
