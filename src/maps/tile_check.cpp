#include "maps/tile_check.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cctype>

namespace orthonav::maps {

const char* to_string(TileVerdict v) {
  switch (v) {
    case TileVerdict::kOk: return "ok";
    case TileVerdict::kEmpty: return "empty";
    case TileVerdict::kNotImage: return "not-an-image";
    case TileVerdict::kTruncated: return "truncated";
    case TileVerdict::kUndecodable: return "undecodable";
    case TileVerdict::kWrongSize: return "wrong-size";
    case TileVerdict::kBlank: return "blank";
    case TileVerdict::kPlaceholder: return "placeholder";
  }
  return "?";
}

namespace {
bool starts_with(const std::vector<uint8_t>& b, std::initializer_list<uint8_t> magic) {
  return b.size() >= magic.size() && std::equal(magic.begin(), magic.end(), b.begin());
}
bool is_jpeg(const std::vector<uint8_t>& b) { return starts_with(b, {0xFF, 0xD8, 0xFF}); }
// The end-of-image marker, allowing for the zero padding some servers append.
bool jpeg_complete(const std::vector<uint8_t>& b) {
  size_t end = b.size();
  while (end > 2 && b[end - 1] == 0) --end;
  return end >= 4 && b[end - 2] == 0xFF && b[end - 1] == 0xD9;
}
}  // namespace

std::optional<DecodedTile> decode_tile(const std::vector<uint8_t>& bytes, int tile_px) {
  if (bytes.empty() || (is_jpeg(bytes) && !jpeg_complete(bytes))) return std::nullopt;
  const cv::Mat buf(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<uint8_t*>(bytes.data()));
  const cv::Mat img = cv::imdecode(buf, cv::IMREAD_UNCHANGED);
  if (img.empty() || img.depth() != CV_8U || img.cols != tile_px || img.rows != tile_px) return std::nullopt;
  DecodedTile d;
  if (img.channels() == 4) {
    std::vector<cv::Mat> ch;
    cv::split(img, ch);
    cv::merge(std::vector<cv::Mat>{ch[0], ch[1], ch[2]}, d.bgr);
    d.valid = ch[3] > 0;
  } else {
    if (img.channels() == 1) cv::cvtColor(img, d.bgr, cv::COLOR_GRAY2BGR);
    else d.bgr = img;
    d.valid = cv::Mat(img.size(), CV_8UC1, cv::Scalar(255));
  }
  return d;
}

TileCheck check_tile_bytes(const std::vector<uint8_t>& bytes, int tile_px) {
  TileCheck c;
  if (bytes.empty()) {
    c.detail = "empty body";
    return c;
  }
  if (is_jpeg(bytes)) {
    c.format = "jpg";
    if (!jpeg_complete(bytes)) {
      c.verdict = TileVerdict::kTruncated;
      c.detail = "JPEG without its end marker (" + std::to_string(bytes.size()) + " bytes)";
      return c;
    }
  } else if (starts_with(bytes, {0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A})) {
    c.format = "png";
    static const uint8_t iend[] = {'I', 'E', 'N', 'D', 0xAE, 0x42, 0x60, 0x82};
    if (bytes.size() < 20 || !std::equal(std::begin(iend), std::end(iend), bytes.end() - 8)) {
      c.verdict = TileVerdict::kTruncated;
      c.detail = "PNG without its IEND chunk (" + std::to_string(bytes.size()) + " bytes)";
      return c;
    }
  } else if (bytes.size() > 12 && starts_with(bytes, {'R', 'I', 'F', 'F'}) && bytes[8] == 'W' && bytes[9] == 'E' &&
             bytes[10] == 'B' && bytes[11] == 'P') {
    c.format = "webp";
  } else {
    c.verdict = TileVerdict::kNotImage;
    std::string head(bytes.begin(), bytes.begin() + static_cast<long>(std::min<size_t>(bytes.size(), 60)));
    for (char& ch : head)
      if (!std::isprint(static_cast<unsigned char>(ch))) ch = ' ';
    const auto first = head.find_first_not_of(' ');
    const char k = first == std::string::npos ? ' ' : head[first];
    c.detail = std::string(k == '<' ? "an HTML/XML body" : k == '{' || k == '[' ? "a JSON body" : "not an image") + ": \"" +
               head + "\"";
    return c;
  }
  const cv::Mat buf(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<uint8_t*>(bytes.data()));
  const cv::Mat img = cv::imdecode(buf, cv::IMREAD_UNCHANGED);
  if (img.empty() || img.depth() != CV_8U) {
    c.verdict = TileVerdict::kUndecodable;
    c.detail = c.format + " that does not decode to an 8-bit image";
    return c;
  }
  if (img.cols != tile_px || img.rows != tile_px) {
    c.verdict = TileVerdict::kWrongSize;
    c.detail = std::to_string(img.cols) + "x" + std::to_string(img.rows) + " px, expected " + std::to_string(tile_px);
    return c;
  }
  cv::Mat grey;
  if (img.channels() == 1) grey = img;
  else cv::cvtColor(img, grey, img.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  cv::Scalar mean, sd;
  cv::meanStdDev(grey, mean, sd);
  if (sd[0] < 2.0) {
    c.verdict = TileVerdict::kBlank;
    c.detail = "uniform tile (grey " + std::to_string(static_cast<int>(mean[0])) + ", s.d. " + std::to_string(sd[0]).substr(0, 4) + ")";
    return c;
  }
  c.verdict = TileVerdict::kOk;
  return c;
}

}  // namespace orthonav::maps
