// Validation of one downloaded imagery tile before it is stored: it must be a complete, decodable
// image of the expected size with real content, not an error page, a blank or a placeholder.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

namespace orthonav::maps {

enum class TileVerdict {
  kOk,
  kEmpty,        // no bytes
  kNotImage,     // an HTML/XML/JSON body (an error page served with 200) or unknown bytes
  kTruncated,    // JPEG without its end marker, PNG without IEND
  kUndecodable,  // the codec rejects it
  kWrongSize,    // not tile_px x tile_px
  kBlank,        // uniform: no imagery (ocean fill, "no data" grey, black)
  kPlaceholder,  // identical bytes served for many different tiles ("imagery not available")
};
const char* to_string(TileVerdict v);

struct TileCheck {
  TileVerdict verdict = TileVerdict::kEmpty;
  std::string format;  // "jpg", "png", "webp"
  std::string detail;
  bool ok() const { return verdict == TileVerdict::kOk; }
};

// Checks the bytes on their own (everything but kPlaceholder).
TileCheck check_tile_bytes(const std::vector<uint8_t>& bytes, int tile_px = 256);

// A stored tile decoded: BGR pixels and the imagery mask (a PNG's alpha; all valid otherwise).
// nullopt when it is not a complete tile_px 8-bit image (a truncated JPEG decodes "successfully"
// with its bottom grey, so its end marker is checked first).
struct DecodedTile {
  cv::Mat bgr, valid;
};
std::optional<DecodedTile> decode_tile(const std::vector<uint8_t>& bytes, int tile_px = 256);

// Providers answer areas without imagery with one identical tile; the same content for
// `threshold` different tiles is a placeholder. Known placeholder hashes can be seeded.
class PlaceholderDetector {
 public:
  explicit PlaceholderDetector(int threshold = 3) : threshold_(threshold) {}
  void seed(uint64_t hash) { counts_[hash] = threshold_; }
  // Counts one more tile with this content; true once it is a placeholder.
  bool observe(uint64_t hash) { return ++counts_[hash] >= threshold_; }
  bool is_placeholder(uint64_t hash) const {
    const auto it = counts_.find(hash);
    return it != counts_.end() && it->second >= threshold_;
  }
  // True exactly when this observation made it one (earlier copies must be revisited).
  bool just_became(uint64_t hash) const {
    const auto it = counts_.find(hash);
    return it != counts_.end() && it->second == threshold_;
  }

 private:
  int threshold_;
  std::unordered_map<uint64_t, int> counts_;
};

}  // namespace orthonav::maps
