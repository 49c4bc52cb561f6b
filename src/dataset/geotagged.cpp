// A folder of geotagged survey photos read as a flight: EXIF GPS position and capture time per
// photo, camera intrinsics from the EXIF focal length and sensor size.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "dataset/exif.hpp"
#include "dataset/internal.hpp"

namespace orthonav::dataset::detail {

namespace fs = std::filesystem;

namespace {

constexpr double kInitialFixSigmaM = 5.0;  // consumer GPS in a photo tag: metres-level
constexpr double kAssumedHfovDeg = 60.0;   // when EXIF tells neither focal length nor sensor size

struct Photo {
  std::string name;
  double time_s = 0.0;
  geo::LatLon position;
  std::optional<double> alt_m;
};

struct SkipCounts {
  int no_gps = 0, no_time = 0, same_time = 0;
};

std::vector<fs::path> jpeg_files(const fs::path& dir) {
  std::vector<fs::path> files;
  std::error_code error;
  for (const fs::directory_entry& entry : fs::directory_iterator(dir, error)) {
    std::string ext = entry.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
    if ((ext == ".jpg" || ext == ".jpeg") && entry.is_regular_file(error)) files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());  // directory order is arbitrary; keep results reproducible
  return files;
}

// The image as stored in the JPEG and as decoded: decoders apply the EXIF orientation, so a rotated
// photo decodes with width and height swapped.
struct PhotoSize {
  cv::Size stored, decoded;
};

// nullopt for a corrupt file: it stays a frame, and load_image reports it when the replay reaches it.
std::optional<PhotoSize> photo_size(const fs::path& file, const exif::Tags& tags) {
  const std::optional<cv::Size> stored = exif::jpeg_size_px(file);
  if (!stored) return std::nullopt;
  const auto orientation = tags.integer(EXIF_IFD_0, EXIF_TAG_ORIENTATION);
  const bool rotated = orientation && *orientation >= 5 && *orientation <= 8;
  return PhotoSize{*stored, rotated ? cv::Size(stored->height, stored->width) : *stored};
}

// Pinhole intrinsics of the decoded image, which may be downscaled from what EXIF describes.
geo::CameraModel camera_from_exif(const exif::Tags& tags, const PhotoSize& size, std::string& how) {
  geo::CameraModel camera;
  camera.width_px = size.decoded.width;
  camera.height_px = size.decoded.height;
  const auto focal_mm = tags.rational(EXIF_IFD_EXIF, EXIF_TAG_FOCAL_LENGTH);
  const auto plane_res = tags.rational(EXIF_IFD_EXIF, EXIF_TAG_FOCAL_PLANE_X_RESOLUTION);
  const auto plane_unit = tags.integer(EXIF_IFD_EXIF, EXIF_TAG_FOCAL_PLANE_RESOLUTION_UNIT);
  const auto exif_width_px = tags.integer(EXIF_IFD_EXIF, EXIF_TAG_PIXEL_X_DIMENSION);
  const auto focal_35mm = tags.integer(EXIF_IFD_EXIF, EXIF_TAG_FOCAL_LENGTH_IN_35MM_FILM);
  double unit_mm = 0.0;  // FocalPlaneResolutionUnit: 2 (the default) inch, 3 cm, 4 mm
  if (!plane_unit || *plane_unit == 2) unit_mm = 25.4;
  if (plane_unit && *plane_unit == 3) unit_mm = 10.0;
  if (plane_unit && *plane_unit == 4) unit_mm = 1.0;

  char text[200];
  if (focal_mm && *focal_mm > 0 && plane_res && *plane_res > 0 && unit_mm > 0) {
    // FocalPlaneXResolution counts pixels of the image EXIF describes (PixelXDimension, along the stored
    // rows); the stored image may be smaller. Square pixels make the result independent of orientation.
    const double stored_width_px = size.stored.width;
    const double described_width_px = exif_width_px && *exif_width_px > 0 ? *exif_width_px : stored_width_px;
    const double pixel_pitch_mm = unit_mm / *plane_res * described_width_px / stored_width_px;
    camera.fx_px = *focal_mm / pixel_pitch_mm;
    std::snprintf(text, sizeof text,
                  "fx from EXIF FocalLength %.2f mm and FocalPlaneXResolution (sensor width %.2f mm)", *focal_mm,
                  described_width_px * unit_mm / *plane_res);
  } else if (focal_35mm && *focal_35mm > 0) {
    // 35 mm film is 36 mm along its long side.
    camera.fx_px = *focal_35mm / 36.0 * std::max(size.stored.width, size.stored.height);
    std::snprintf(text, sizeof text, "fx from EXIF FocalLengthIn35mmFilm %.0f mm", *focal_35mm);
  } else {
    camera.fx_px = camera.width_px / 2.0 / std::tan(kAssumedHfovDeg / 2.0 * std::numbers::pi / 180.0);
    std::snprintf(text, sizeof text,
                  "EXIF gives no focal length with sensor size: ASSUMED %.0f deg horizontal field of view",
                  kAssumedHfovDeg);
  }
  how = text;
  camera.fy_px = camera.fx_px;  // square pixels
  camera.cx_px = (camera.width_px - 1.0) / 2.0;
  camera.cy_px = (camera.height_px - 1.0) / 2.0;
  camera.q_cam_to_body = geo::CameraModel::nadir_mount();
  return camera;
}

std::string folder_name(const fs::path& dir) {
  const fs::path clean = dir.has_filename() ? dir : dir.parent_path();
  const std::string name = clean.filename().string();
  return name == "images" && clean.has_parent_path() ? clean.parent_path().filename().string() : name;
}

}  // namespace

bool has_geotagged_jpeg(const fs::path& dir) {
  for (const fs::path& file : jpeg_files(dir)) {
    if (exif::gps_position(exif::Tags::read(file))) return true;
  }
  return false;
}

GeotaggedFlight read_geotagged_folder(const fs::path& dir) {
  std::vector<Photo> photos;
  SkipCounts skipped;
  std::optional<cv::Size> size_px;
  std::string focal_note;
  geo::CameraModel camera;
  for (const fs::path& file : jpeg_files(dir)) {
    const exif::Tags tags = exif::Tags::read(file);
    const auto position = exif::gps_position(tags);
    const auto time_s = exif::capture_time_s(tags);
    if (!position) ++skipped.no_gps;
    if (position && !time_s) ++skipped.no_time;
    if (!position || !time_s) continue;
    const std::optional<PhotoSize> photo = photo_size(file, tags);
    const cv::Size size = photo ? photo->decoded : cv::Size();
    if (photo && !size_px) {
      size_px = size;
      camera = camera_from_exif(tags, *photo, focal_note);
    } else if (photo && size != *size_px) {
      throw DatasetError(file.string(), 0, 0,
                         "image is " + std::to_string(size.width) + "x" + std::to_string(size.height) +
                             " but the first photo is " + std::to_string(size_px->width) + "x" +
                             std::to_string(size_px->height) +
                             "; a survey folder must come from one camera at one resolution");
    }
    photos.push_back({file.filename().string(), *time_s, *position, exif::gps_altitude_m(tags)});
  }
  if (photos.empty())
    throw DatasetError(dir.string(), 0, 0, "no JPEG photo here has both an EXIF GPS position and a capture time");
  if (!size_px) throw DatasetError(dir.string(), 0, 0, "no geotagged photo here has a readable JPEG header");

  std::stable_sort(photos.begin(), photos.end(), [](const Photo& a, const Photo& b) { return a.time_s < b.time_s; });
  // Frames need strictly increasing time; a second photo within the same instant adds nothing usable.
  const auto duplicate = std::unique(photos.begin(), photos.end(),
                                     [](const Photo& a, const Photo& b) { return b.time_s - a.time_s < 1e-6; });
  skipped.same_time = static_cast<int>(photos.end() - duplicate);
  photos.erase(duplicate, photos.end());

  GeotaggedFlight out;
  Dataset& dataset = out.dataset;
  dataset.dir = dir;
  FlightInfo& flight = dataset.flight;
  flight.name = folder_name(dir);
  flight.camera = camera;
  const Photo& first = photos.front();
  flight.initial_fix = {first.position.lat_deg, first.position.lon_deg, first.alt_m.value_or(0.0)};
  flight.initial_fix_sigma_m = kInitialFixSigmaM;
  for (const Photo& p : photos) {
    const double t_s = p.time_s - first.time_s;
    dataset.frames.push_back({t_s, p.name, p.alt_m, std::nullopt, std::nullopt, std::nullopt});
    out.truth.push_back({t_s, {p.position.lat_deg, p.position.lon_deg, p.alt_m.value_or(0.0)}, {}, {}, {}});
  }
  if (photos.size() >= 2) {
    std::vector<double> intervals_s;
    for (size_t i = 1; i < photos.size(); ++i) intervals_s.push_back(photos[i].time_s - photos[i - 1].time_s);
    std::nth_element(intervals_s.begin(), intervals_s.begin() + intervals_s.size() / 2, intervals_s.end());
    flight.frame_rate_hz = 1.0 / intervals_s[intervals_s.size() / 2];
  }

  flight.notes = "geotagged JPEG folder: frames, initial fix and truth from EXIF GPS and capture time; " + focal_note +
                 "; camera assumed nadir-mounted with image top = nose, no lens distortion; alt_m is EXIF "
                 "GPSAltitude (usually above mean sea level); initial velocity and ground elevation unknown (0); no "
                 "map (give one)";
  if (skipped.no_gps) flight.notes += "; " + std::to_string(skipped.no_gps) + " photo(s) skipped: no EXIF GPS position";
  if (skipped.no_time)
    flight.notes += "; " + std::to_string(skipped.no_time) + " photo(s) skipped: no EXIF capture time";
  if (skipped.same_time)
    flight.notes += "; " + std::to_string(skipped.same_time) + " photo(s) skipped: same capture time as another";
  return out;
}

}  // namespace orthonav::dataset::detail
