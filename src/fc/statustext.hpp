// STATUSTEXT alerts to the ground station over a radio with little bandwidth: texts longer than
// 50 characters are split into chunks (id / chunk_seq), the same alert repeated within a window is
// suppressed, and a token bucket caps the frame rate so alerts can never flood the link. The most
// severe alerts leave first and are the last to be dropped when the queue is full.
#pragma once

#include <cstdint>
#include <deque>
#include <mutex>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "mavlink/messages.hpp"

namespace orthonav::fc {

inline constexpr std::size_t kStatusTextChunk = 50;

struct StatusTextConfig {
  double frames_per_s = 2.0;         // sustained STATUSTEXT frames per second
  double burst_frames = 6.0;         // bucket size (covers one 200-character alert)
  double duplicate_window_s = 10.0;  // identical severity+text inside this window is suppressed
  std::size_t queue_max = 16;
  std::size_t max_text_len = 200;    // longer texts are cut (with "...")
};

struct StatusTextStats {
  uint64_t posted = 0;
  uint64_t frames_sent = 0;
  uint64_t suppressed_duplicates = 0;
  uint64_t dropped_queue_full = 0;
  uint64_t truncated = 0;
};

// Splits `text` into STATUSTEXT frames. One chunk: id 0. Several: id `id` (non-zero), chunk_seq
// 0..n-1; a text that exactly fills its last chunk gets an extra empty chunk so the receiver sees
// the terminating NUL.
std::vector<mavlink::Statustext> chunk_statustext(uint8_t severity, std::string_view text, uint16_t id);

class StatusTextOutbox {
 public:
  explicit StatusTextOutbox(StatusTextConfig cfg = {});

  // Thread-safe. False when suppressed as a duplicate or dropped because the queue was full.
  bool post(uint8_t severity, std::string_view text, double t_s);
  // Frames that may be sent now (rate limit applied). Called by the housekeeping thread.
  std::vector<mavlink::Statustext> drain(double t_s);
  StatusTextStats stats() const;

 private:
  struct Pending {
    uint8_t severity;
    std::string text;
    uint64_t order;
  };
  StatusTextConfig cfg_;
  mutable std::mutex mutex_;
  std::deque<Pending> queue_;
  std::unordered_map<std::string, double> last_posted_;  // key: severity + text
  double tokens_;
  double last_refill_t_s_ = -1.0;
  uint16_t next_id_ = 1;
  uint64_t order_ = 0;
  StatusTextStats stats_;
};

}  // namespace orthonav::fc
