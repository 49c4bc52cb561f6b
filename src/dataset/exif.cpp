#include "dataset/exif.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>

#include <libexif/exif-loader.h>

namespace orthonav::dataset::exif {

namespace fs = std::filesystem;

Tags Tags::read(const fs::path& file) {
  // The EXIF block only; without FOLLOW_SPECIFICATION so that libexif does not invent default tags.
  Tags tags;
  ExifLoader* loader = exif_loader_new();
  if (!loader) return tags;
  exif_loader_write_file(loader, file.c_str());
  const unsigned char* buffer = nullptr;
  unsigned int size = 0;
  exif_loader_get_buf(loader, &buffer, &size);
  if (buffer && size > 0) {
    if (ExifData* data = exif_data_new()) {
      exif_data_unset_option(data, EXIF_DATA_OPTION_FOLLOW_SPECIFICATION);
      exif_data_load_data(data, buffer, size);
      tags.data_.reset(data, exif_data_unref);
      tags.order_ = exif_data_get_byte_order(data);
    }
  }
  exif_loader_unref(loader);
  return tags;
}

std::optional<double> Tags::rational(ExifIfd ifd, int tag, unsigned index) const {
  const ExifEntry* e = entry(ifd, tag);
  if (!e || index >= e->components) return std::nullopt;
  if (e->format == EXIF_FORMAT_RATIONAL) {
    const ExifRational r = exif_get_rational(e->data + 8 * index, order_);
    if (r.denominator == 0) return std::nullopt;
    return static_cast<double>(r.numerator) / r.denominator;
  }
  if (e->format == EXIF_FORMAT_SRATIONAL) {
    const ExifSRational r = exif_get_srational(e->data + 8 * index, order_);
    if (r.denominator == 0) return std::nullopt;
    return static_cast<double>(r.numerator) / r.denominator;
  }
  return integer(ifd, tag, index);
}

std::optional<double> Tags::integer(ExifIfd ifd, int tag, unsigned index) const {
  const ExifEntry* e = entry(ifd, tag);
  if (!e || index >= e->components) return std::nullopt;
  switch (e->format) {
    case EXIF_FORMAT_BYTE:
      return e->data[index];
    case EXIF_FORMAT_SHORT:
      return exif_get_short(e->data + 2 * index, order_);
    case EXIF_FORMAT_LONG:
      return exif_get_long(e->data + 4 * index, order_);
    default:
      return std::nullopt;
  }
}

std::string Tags::text(ExifIfd ifd, int tag) const {
  const ExifEntry* e = entry(ifd, tag);
  if (!e || e->format != EXIF_FORMAT_ASCII || !e->data) return {};
  std::string s(reinterpret_cast<const char*>(e->data), e->size);
  s.erase(std::find(s.begin(), s.end(), '\0'), s.end());
  return s;
}

const ExifEntry* Tags::entry(ExifIfd ifd, int tag) const {
  if (!data_) return nullptr;
  const ExifEntry* e = exif_content_get_entry(data_->ifd[ifd], static_cast<ExifTag>(tag));
  return e && e->data ? e : nullptr;
}

namespace {

// Degrees/minutes/seconds with N/S or E/W; nullopt when the tag is absent or malformed.
std::optional<double> gps_degrees(const Tags& tags, int value_tag, int ref_tag, char negative_ref) {
  const auto d = tags.rational(EXIF_IFD_GPS, value_tag, 0), m = tags.rational(EXIF_IFD_GPS, value_tag, 1),
             s = tags.rational(EXIF_IFD_GPS, value_tag, 2);
  const std::string ref = tags.text(EXIF_IFD_GPS, ref_tag);
  if (!d || !m || !s || ref.empty()) return std::nullopt;
  const double degrees = *d + *m / 60.0 + *s / 3600.0;
  return ref[0] == negative_ref ? -degrees : degrees;
}

// "YYYY:MM:DD HH:MM:SS" (+ sub-second digits) as seconds since 1970, in the camera's clock.
std::optional<double> exif_time_s(const std::string& stamp, const std::string& subsec) {
  int y, mo, d, h, mi, s;
  char tail;
  if (std::sscanf(stamp.c_str(), "%4d:%2d:%2d %2d:%2d:%2d%c", &y, &mo, &d, &h, &mi, &s, &tail) != 6)
    return std::nullopt;
  const std::chrono::year_month_day date{std::chrono::year(y), std::chrono::month(static_cast<unsigned>(mo)),
                                         std::chrono::day(static_cast<unsigned>(d))};
  if (!date.ok() || h > 23 || mi > 59 || s > 60) return std::nullopt;
  const double days = static_cast<double>(std::chrono::sys_days(date).time_since_epoch().count());
  double fraction = 0.0, scale = 0.1;
  for (const char c : subsec) {
    if (c < '0' || c > '9') break;
    fraction += (c - '0') * scale;
    scale /= 10.0;
  }
  return days * 86400.0 + h * 3600.0 + mi * 60.0 + s + fraction;
}

}  // namespace

std::optional<geo::LatLon> gps_position(const Tags& tags) {
  const auto lat = gps_degrees(tags, EXIF_TAG_GPS_LATITUDE, EXIF_TAG_GPS_LATITUDE_REF, 'S');
  const auto lon = gps_degrees(tags, EXIF_TAG_GPS_LONGITUDE, EXIF_TAG_GPS_LONGITUDE_REF, 'W');
  if (!lat || !lon) return std::nullopt;
  const geo::LatLon p{*lat, *lon};
  return geo::is_valid(p) && !(p.lat_deg == 0.0 && p.lon_deg == 0.0) ? std::optional(p) : std::nullopt;
}

std::optional<double> gps_altitude_m(const Tags& tags) {
  const auto alt = tags.rational(EXIF_IFD_GPS, EXIF_TAG_GPS_ALTITUDE);
  const auto ref = tags.integer(EXIF_IFD_GPS, EXIF_TAG_GPS_ALTITUDE_REF);
  if (!alt) return std::nullopt;
  return ref && *ref == 1 ? -*alt : *alt;  // ref 1: below sea level
}

std::optional<double> capture_time_s(const Tags& tags) {
  if (auto t = exif_time_s(tags.text(EXIF_IFD_EXIF, EXIF_TAG_DATE_TIME_ORIGINAL),
                           tags.text(EXIF_IFD_EXIF, EXIF_TAG_SUB_SEC_TIME_ORIGINAL)))
    return t;
  return exif_time_s(tags.text(EXIF_IFD_0, EXIF_TAG_DATE_TIME), tags.text(EXIF_IFD_EXIF, EXIF_TAG_SUB_SEC_TIME));
}

// Width and height from the JPEG frame header, without decoding the image.
std::optional<cv::Size> jpeg_size_px(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  auto byte = [&in]() { return in.get(); };
  if (byte() != 0xFF || byte() != 0xD8) return std::nullopt;
  while (in) {
    int marker = byte();
    if (marker != 0xFF) return std::nullopt;
    while (marker == 0xFF) marker = byte();
    if (marker == 0xD9 || marker == 0xDA || marker < 0) return std::nullopt;  // no frame header before the scan
    if (marker == 0x01 || (marker >= 0xD0 && marker <= 0xD7)) continue;       // markers without a length
    const int length = (byte() << 8) | byte();
    const bool is_frame_header = marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
    if (is_frame_header) {
      byte();  // sample precision
      const int height = (byte() << 8) | byte();
      const int width = (byte() << 8) | byte();
      if (!in || width <= 0 || height <= 0) return std::nullopt;
      return cv::Size(width, height);
    }
    in.seekg(length - 2, std::ios::cur);
  }
  return std::nullopt;
}

}  // namespace orthonav::dataset::exif
