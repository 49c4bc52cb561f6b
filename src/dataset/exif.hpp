// Internal to the dataset library: the EXIF tags of a photo (through libexif) and a JPEG's size.
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>

#include <libexif/exif-data.h>
#include <opencv2/core.hpp>

#include "geo/geo.hpp"

namespace orthonav::dataset::exif {

// The EXIF block of one photo; every lookup gives nothing when the file has none.
class Tags {
 public:
  static Tags read(const std::filesystem::path& file);

  // RATIONAL/SRATIONAL (or integer) component `index` of a tag; nullopt if absent or 0-denominator.
  std::optional<double> rational(ExifIfd ifd, int tag, unsigned index = 0) const;
  // BYTE/SHORT/LONG component `index` of a tag.
  std::optional<double> integer(ExifIfd ifd, int tag, unsigned index = 0) const;
  // An ASCII tag without its terminating NUL; empty if absent.
  std::string text(ExifIfd ifd, int tag) const;

 private:
  const ExifEntry* entry(ExifIfd ifd, int tag) const;
  std::shared_ptr<ExifData> data_;
  ExifByteOrder order_ = EXIF_BYTE_ORDER_MOTOROLA;
};

// GPSLatitude/Longitude with their refs; a 0, 0 position counts as none (cameras write it without a fix).
std::optional<geo::LatLon> gps_position(const Tags& tags);
// GPSAltitude with GPSAltitudeRef, in whatever reference the camera used (usually mean sea level).
std::optional<double> gps_altitude_m(const Tags& tags);
// DateTimeOriginal + SubSecTimeOriginal (else DateTime + SubSecTime) as seconds on the camera's clock.
std::optional<double> capture_time_s(const Tags& tags);
// Width and height from the JPEG frame header, without decoding the image.
std::optional<cv::Size> jpeg_size_px(const std::filesystem::path& file);

}  // namespace orthonav::dataset::exif
