// frames.csv, imu.csv and truth.csv: strict readers and deterministic writers.
#include <cmath>
#include <fstream>

#include "dataset/csv.hpp"
#include "dataset/internal.hpp"

namespace orthonav::dataset {

namespace fs = std::filesystem;

namespace {

// The three attitude columns come as a group, and so do their values in each row.
struct AttitudeColumns {
  int roll = -1, pitch = -1, yaw = -1;

  explicit AttitudeColumns(const csv::Reader& in)
      : roll(in.column("roll_deg")), pitch(in.column("pitch_deg")), yaw(in.column("yaw_deg")) {
    const int present = (roll >= 0) + (pitch >= 0) + (yaw >= 0);
    if (present != 0 && present != 3)
      throw DatasetError(in.file(), 1, 0, "roll_deg, pitch_deg and yaw_deg must be given together or not at all");
  }

  void read(const csv::Reader& in, std::optional<double>& r, std::optional<double>& p, std::optional<double>& y) const {
    r = in.optional_number(roll);
    p = in.optional_number(pitch);
    y = in.optional_number(yaw);
    if (r.has_value() != p.has_value() || r.has_value() != y.has_value())
      in.fail(!r ? roll : !p ? pitch : yaw, "roll_deg, pitch_deg and yaw_deg must be all filled or all empty");
  }
};

// Time must grow so that consumers can interpolate and search without sorting.
void check_increasing(const csv::Reader& in, int t_column, double t_s, std::optional<double>& previous_t_s) {
  if (previous_t_s && !(t_s > *previous_t_s))
    in.fail(t_column, "t_s " + csv::exact(t_s) + " does not increase (previous row: " + csv::exact(*previous_t_s) +
                          "); rows must be in strictly increasing time");
  previous_t_s = t_s;
}

std::ofstream open_for_writing(const fs::path& file) {
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  if (!out) throw DatasetError(file.string(), 0, 0, "cannot write file (does its folder exist and is it writable?)");
  return out;
}

void finish(std::ofstream& out, const fs::path& file) {
  out.flush();
  if (!out) throw DatasetError(file.string(), 0, 0, "writing failed (disk full?)");
}

constexpr int kExact = -1;

// A number as the reader will accept it back; NaN/inf would make the file unreadable, so refuse them here.
std::string field(const fs::path& file, const char* what, double value, int decimals) {
  if (!std::isfinite(value))
    throw DatasetError(file.string(), 0, 0,
                       std::string("cannot write ") + what + " " + std::to_string(value) +
                           ": values must be finite (leave optional values unset instead)");
  return decimals == kExact ? csv::exact(value) : csv::fixed(value, decimals);
}

std::string optional_field(const fs::path& file, const char* what, const std::optional<double>& value, int decimals) {
  return value ? field(file, what, *value, decimals) : std::string();
}

bool has_attitude(const auto& records) {
  for (const auto& r : records)
    if (r.roll_deg || r.pitch_deg || r.yaw_deg) return true;
  return false;
}

std::string attitude_fields(const fs::path& file, const auto& r) {
  if (r.roll_deg.has_value() != r.pitch_deg.has_value() || r.roll_deg.has_value() != r.yaw_deg.has_value())
    throw DatasetError(
        file.string(), 0, 0,
        "record at t_s " + std::to_string(r.t_s) + " has only part of roll/pitch/yaw; set all three or none");
  return "," + optional_field(file, "roll_deg", r.roll_deg, 6) + "," +
         optional_field(file, "pitch_deg", r.pitch_deg, 6) + "," + optional_field(file, "yaw_deg", r.yaw_deg, 6);
}

}  // namespace

namespace detail {

std::vector<FrameRecord> read_frames_csv(const fs::path& file) {
  csv::Reader in(file);
  const int t = in.required_column("t_s"), image = in.required_column("image"), alt = in.column("alt_m");
  const AttitudeColumns attitude(in);
  std::vector<FrameRecord> frames;
  std::optional<double> previous_t_s;
  while (in.next_row()) {
    FrameRecord f;
    f.t_s = in.number(t);
    check_increasing(in, t, f.t_s, previous_t_s);
    if (in.empty(image)) in.fail(image, "image is empty; name the frame's image file");
    f.image = std::string(in.text(image));
    f.alt_m = in.optional_number(alt);
    attitude.read(in, f.roll_deg, f.pitch_deg, f.yaw_deg);
    frames.push_back(std::move(f));
  }
  return frames;
}

std::vector<ImuSample> read_imu_csv(const fs::path& file) {
  csv::Reader in(file);
  const int t = in.required_column("t_s");
  int columns[6];
  const char* names[6] = {"gx", "gy", "gz", "ax", "ay", "az"};
  for (int i = 0; i < 6; ++i) columns[i] = in.required_column(names[i]);
  std::vector<ImuSample> imu;
  std::optional<double> previous_t_s;
  while (in.next_row()) {
    ImuSample s;
    s.t_s = in.number(t);
    check_increasing(in, t, s.t_s, previous_t_s);
    s.gyro_radps = {in.number(columns[0]), in.number(columns[1]), in.number(columns[2])};
    s.accel_mps2 = {in.number(columns[3]), in.number(columns[4]), in.number(columns[5])};
    imu.push_back(s);
  }
  return imu;
}

std::vector<TruthRecord> read_truth_csv(const fs::path& file) {
  csv::Reader in(file);
  const int t = in.required_column("t_s"), lat = in.required_column("lat_deg"), lon = in.required_column("lon_deg"),
            alt = in.required_column("alt_m");
  const AttitudeColumns attitude(in);
  std::vector<TruthRecord> truth;
  std::optional<double> previous_t_s;
  while (in.next_row()) {
    TruthRecord r;
    r.t_s = in.number(t);
    check_increasing(in, t, r.t_s, previous_t_s);
    r.position = {in.number(lat), in.number(lon), in.number(alt)};
    if (std::abs(r.position.lat_deg) > 90.0)
      in.fail(lat, "lat_deg " + csv::exact(r.position.lat_deg) + " is outside [-90, 90]");
    if (std::abs(r.position.lon_deg) > 180.0)
      in.fail(lon, "lon_deg " + csv::exact(r.position.lon_deg) + " is outside [-180, 180]");
    attitude.read(in, r.roll_deg, r.pitch_deg, r.yaw_deg);
    truth.push_back(r);
  }
  return truth;
}

}  // namespace detail

// Fixed decimals keep the files readable and diffable: 1e-9 s, 1e-9 deg (0.1 mm), 1e-6 m and deg.
void write_frames_csv(const fs::path& file, const std::vector<FrameRecord>& frames) {
  std::ofstream out = open_for_writing(file);
  const bool attitude = has_attitude(frames);
  out << "t_s,image,alt_m" << (attitude ? ",roll_deg,pitch_deg,yaw_deg" : "") << "\n";
  for (const FrameRecord& f : frames) {
    out << field(file, "t_s", f.t_s, 9) << "," << csv::checked_text(file, "image name", f.image) << ","
        << optional_field(file, "alt_m", f.alt_m, 6) << (attitude ? attitude_fields(file, f) : "") << "\n";
  }
  finish(out, file);
}

// IMU values are written exactly: integrating rounded samples would drift from the simulation.
void write_imu_csv(const fs::path& file, const std::vector<ImuSample>& imu) {
  std::ofstream out = open_for_writing(file);
  out << "t_s,gx,gy,gz,ax,ay,az\n";
  for (const ImuSample& s : imu) {
    out << field(file, "t_s", s.t_s, kExact);
    for (int i = 0; i < 3; ++i) out << "," << field(file, "gyro", s.gyro_radps[i], kExact);
    for (int i = 0; i < 3; ++i) out << "," << field(file, "accel", s.accel_mps2[i], kExact);
    out << "\n";
  }
  finish(out, file);
}

void write_truth_csv(const fs::path& file, const std::vector<TruthRecord>& truth) {
  std::ofstream out = open_for_writing(file);
  const bool attitude = has_attitude(truth);
  out << "t_s,lat_deg,lon_deg,alt_m" << (attitude ? ",roll_deg,pitch_deg,yaw_deg" : "") << "\n";
  for (const TruthRecord& r : truth) {
    out << field(file, "t_s", r.t_s, 9) << "," << field(file, "lat_deg", r.position.lat_deg, 9) << ","
        << field(file, "lon_deg", r.position.lon_deg, 9) << "," << field(file, "alt_m", r.position.alt_m, 6)
        << (attitude ? attitude_fields(file, r) : "") << "\n";
  }
  finish(out, file);
}

}  // namespace orthonav::dataset
