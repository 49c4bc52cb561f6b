// A replay dataset played as a live camera: frame i is delivered at open + (t_i - t_0).
#include <chrono>
#include <thread>

#include <spdlog/spdlog.h>

#include "camera/sources.hpp"
#include "dataset/dataset.hpp"

namespace orthonav::camera {

namespace {

class DatasetSource final : public FrameSource {
 public:
  DatasetSource(std::string dir, const SourceOptions& o) : dir_(std::move(dir)), o_(o) {}
  std::string describe() const override { return "dataset " + dir_; }
  std::string open() override {
    try {
      ds_ = dataset::load_dataset(dir_);
    } catch (const std::exception& e) {
      return e.what();
    }
    if (ds_.frames.empty()) return "dataset " + dir_ + " has no frames";
    next_ = 0;
    t_open_ = o_.clock();
    return {};
  }
  void close() override {}
  ReadResult read(CapturedFrame& out, int timeout_ms) override {
    while (next_ < ds_.frames.size()) {
      const auto& fr = ds_.frames[next_];
      const double due = t_open_ + (fr.t_s - ds_.frames.front().t_s);
      const double now = o_.clock();
      if (due > now) {
        const double wait = std::min(due - now, timeout_ms * 1e-3);
        std::this_thread::sleep_for(std::chrono::duration<double>(wait));
        if (o_.clock() < due) return {ReadStatus::kTimeout, {}};
      }
      ++next_;
      try {
        out.image = ds_.load_image(fr);
      } catch (const dataset::DatasetError& e) {
        spdlog::warn("camera: {}: frame skipped: {}", describe(), e.what());
        continue;
      }
      out.t_s = due + o_.config.time_offset_s;
      out.seq = next_;
      return {};
    }
    return {ReadStatus::kEnd, "end of dataset"};
  }

 private:
  std::string dir_;
  SourceOptions o_;
  dataset::Dataset ds_;
  std::size_t next_ = 0;
  double t_open_ = 0.0;
};

}  // namespace

std::unique_ptr<FrameSource> make_dataset_source(const std::string& dir, const SourceOptions& o) {
  return std::make_unique<DatasetSource>(dir, o);
}

}  // namespace orthonav::camera
