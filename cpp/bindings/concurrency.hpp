// How the bindings keep objects with state safe when Python threads share them. The bindings
// release the GIL for every long call, so the GIL alone protects nothing:
// - ExclusiveUse: an object whose calls must come in a meaningful order (Odometry: which frame is
//   registered first decides the world) refuses a second concurrent call with a clear error.
// - A Reader serialises its calls instead (a std::mutex taken with the GIL released): several
//   threads may pull frames from one stream, each frame going to exactly one of them.
#pragma once

#include <atomic>
#include <string>

#include "lidarnn/error.hpp"

namespace lidarnn_py {

class ExclusiveUse {
 public:
  /// Held for one call; the constructor throws lidarnn::Error if another thread holds one.
  class Lease {
   public:
    Lease(ExclusiveUse& u, const char* what) : u_(u) {
      if (u_.busy_.exchange(true, std::memory_order_acquire))
        throw lidarnn::Error(std::string(what) +
                             " is already running in another thread: this object keeps state "
                             "between calls and is not meant for concurrent use (give each thread "
                             "its own, or serialise the calls with a lock)");
    }
    ~Lease() { u_.busy_.store(false, std::memory_order_release); }
    Lease(const Lease&) = delete;
    Lease& operator=(const Lease&) = delete;

   private:
    ExclusiveUse& u_;
  };

 private:
  std::atomic<bool> busy_{false};
};

}  // namespace lidarnn_py
