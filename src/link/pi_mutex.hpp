// A mutex with priority inheritance (PTHREAD_PRIO_INHERIT), for locks on the GPS_INPUT send path:
// when the real-time timer thread waits on a lock that a normal-priority thread holds, the holder
// runs at the timer's priority until it lets go, so busy cores cannot stretch the wait.
#pragma once

#include <pthread.h>

namespace orthonav::link {

class PiMutex {
 public:
  PiMutex() {
    pthread_mutexattr_t a;
    pthread_mutexattr_init(&a);
    pthread_mutexattr_setprotocol(&a, PTHREAD_PRIO_INHERIT);
    pthread_mutex_init(&m_, &a);
    pthread_mutexattr_destroy(&a);
  }
  ~PiMutex() { pthread_mutex_destroy(&m_); }
  PiMutex(const PiMutex&) = delete;
  PiMutex& operator=(const PiMutex&) = delete;

  void lock() { pthread_mutex_lock(&m_); }
  bool try_lock() { return pthread_mutex_trylock(&m_) == 0; }
  void unlock() { pthread_mutex_unlock(&m_); }

 private:
  pthread_mutex_t m_;
};

}  // namespace orthonav::link
