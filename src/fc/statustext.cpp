#include "fc/statustext.hpp"

#include <algorithm>

namespace orthonav::fc {

std::vector<mavlink::Statustext> chunk_statustext(uint8_t severity, std::string_view text, uint16_t id) {
  std::vector<mavlink::Statustext> out;
  const std::size_t n = text.size();
  if (n <= kStatusTextChunk) {
    mavlink::Statustext m;
    m.severity = severity;
    std::copy(text.begin(), text.end(), m.text.begin());
    out.push_back(m);
    return out;
  }
  const std::size_t chunks = n / kStatusTextChunk + 1;  // +1: a partial last chunk, or the empty terminator
  for (std::size_t i = 0; i < chunks; ++i) {
    mavlink::Statustext m;
    m.severity = severity;
    m.id = id == 0 ? 1 : id;
    m.chunk_seq = static_cast<uint8_t>(i);
    const std::size_t from = i * kStatusTextChunk;
    const std::size_t len = std::min(kStatusTextChunk, n - std::min(n, from));
    std::copy(text.begin() + static_cast<std::ptrdiff_t>(from), text.begin() + static_cast<std::ptrdiff_t>(from + len),
              m.text.begin());
    out.push_back(m);
  }
  return out;
}

StatusTextOutbox::StatusTextOutbox(StatusTextConfig cfg) : cfg_(cfg), tokens_(cfg.burst_frames) {}

bool StatusTextOutbox::post(uint8_t severity, std::string_view text_in, double t_s) {
  // Printable ASCII only: ground stations render STATUSTEXT as-is.
  std::string text;
  text.reserve(std::min(text_in.size(), cfg_.max_text_len));
  for (const char c : text_in) text.push_back(c >= 0x20 && c < 0x7F ? c : '?');
  std::lock_guard lock(mutex_);
  ++stats_.posted;
  if (text.size() > cfg_.max_text_len) {
    text.resize(cfg_.max_text_len - 3);
    text += "...";
    ++stats_.truncated;
  }
  const std::string key = std::to_string(severity) + '|' + text;
  if (auto it = last_posted_.find(key); it != last_posted_.end() && t_s - it->second < cfg_.duplicate_window_s) {
    ++stats_.suppressed_duplicates;
    return false;
  }
  // Forget old keys so the map stays small.
  if (last_posted_.size() > 256) {
    for (auto it = last_posted_.begin(); it != last_posted_.end();)
      it = t_s - it->second >= cfg_.duplicate_window_s ? last_posted_.erase(it) : std::next(it);
  }
  last_posted_[key] = t_s;
  if (queue_.size() >= cfg_.queue_max) {
    // Drop the least severe (highest number, newest among equals); that may be this one.
    auto worst = std::max_element(queue_.begin(), queue_.end(), [](const Pending& a, const Pending& b) {
      return a.severity != b.severity ? a.severity < b.severity : a.order < b.order;
    });
    ++stats_.dropped_queue_full;
    if (worst->severity <= severity) return false;
    queue_.erase(worst);
  }
  queue_.push_back({severity, std::move(text), order_++});
  return true;
}

std::vector<mavlink::Statustext> StatusTextOutbox::drain(double t_s) {
  std::lock_guard lock(mutex_);
  if (last_refill_t_s_ >= 0.0 && t_s > last_refill_t_s_)
    tokens_ = std::min(cfg_.burst_frames, tokens_ + (t_s - last_refill_t_s_) * cfg_.frames_per_s);
  last_refill_t_s_ = t_s;
  std::vector<mavlink::Statustext> out;
  while (!queue_.empty()) {
    // Most severe first (lowest MAV_SEVERITY value), FIFO among equals.
    auto best = std::min_element(queue_.begin(), queue_.end(), [](const Pending& a, const Pending& b) {
      return a.severity != b.severity ? a.severity < b.severity : a.order < b.order;
    });
    const std::size_t frames = best->text.size() <= kStatusTextChunk ? 1 : best->text.size() / kStatusTextChunk + 1;
    if (tokens_ < static_cast<double>(frames)) break;
    const uint16_t id = frames > 1 ? next_id_ : 0;
    if (frames > 1 && ++next_id_ == 0) next_id_ = 1;
    auto chunks = chunk_statustext(best->severity, best->text, id);
    tokens_ -= static_cast<double>(chunks.size());
    stats_.frames_sent += chunks.size();
    out.insert(out.end(), chunks.begin(), chunks.end());
    queue_.erase(best);
  }
  return out;
}

StatusTextStats StatusTextOutbox::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

}  // namespace orthonav::fc
