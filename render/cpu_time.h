// CPU time of the calling process and thread, in milliseconds, for figures that must hold on a
// shared machine (wall time there depends on the neighbours; CPU time much less). Linux/POSIX.
#pragma once

#include <ctime>

namespace clshade {

// User + system time of every thread of the process (PoCL's worker threads and the encoder's too).
inline double process_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) * 1e3 + double(ts.tv_nsec) * 1e-6;
}

// The calling thread's alone.
inline double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return double(ts.tv_sec) * 1e3 + double(ts.tv_nsec) * 1e-6;
}

}  // namespace clshade
