#include "sim/geometric_change.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>

#include <opencv2/imgproc.hpp>

#include "sim/appearance.hpp"
#include "sim/random.hpp"
#include "sim/sim_error.hpp"

namespace orthonav::sim {

namespace {

constexpr double kPi = std::numbers::pi;

std::vector<cv::Point> rotated_rect(double cx, double cy, double len, double wid, double angle) {
  const double c = std::cos(angle), s = std::sin(angle);
  std::vector<cv::Point> out;
  for (const auto& [u, v] : std::array<std::pair<double, double>, 4>{{{-1, -1}, {1, -1}, {1, 1}, {-1, 1}}}) {
    const double x = 0.5 * len * u, y = 0.5 * wid * v;
    out.emplace_back(int(std::lround(cx + c * x - s * y)), int(std::lround(cy + s * x + c * y)));
  }
  return out;
}

// Shift of the polygon's points.
std::vector<cv::Point> shifted(const std::vector<cv::Point>& poly, cv::Point2f d) {
  std::vector<cv::Point> out;
  for (const auto& p : poly) out.emplace_back(int(std::lround(double(p.x) + d.x)), int(std::lround(double(p.y) + d.y)));
  return out;
}

cv::Rect bounds_of(const std::vector<cv::Point>& poly, int margin, cv::Size size) {
  cv::Rect r = cv::boundingRect(poly);
  r.x -= margin, r.y -= margin, r.width += 2 * margin, r.height += 2 * margin;
  return r & cv::Rect(0, 0, size.width, size.height);
}

// Paints `colour` (with multiplicative grain) into img where mask (same ROI) is set.
void paint(cv::Mat& roi, const cv::Mat& mask, const cv::Vec3f& colour, Rng& rng, double grain) {
  for (int y = 0; y < roi.rows; ++y) {
    cv::Vec3b* p = roi.ptr<cv::Vec3b>(y);
    const uint8_t* m = mask.ptr<uint8_t>(y);
    for (int x = 0; x < roi.cols; ++x) {
      if (!m[x]) continue;
      const double a = m[x] / 255.0, g = 1.0 + grain * rng.normal();
      for (int k = 0; k < 3; ++k) p[x][k] = cv::saturate_cast<uint8_t>((1 - a) * p[x][k] + a * colour[k] * g);
    }
  }
}

// A tree crown: a dome lit from the sun's side (brighter towards it, darker at the rim), with leaf grain.
void paint_crown(cv::Mat& roi, cv::Point2f centre, double radius, cv::Point2f sun_dir, const cv::Vec3f& colour, Rng& rng) {
  for (int y = 0; y < roi.rows; ++y) {
    cv::Vec3b* p = roi.ptr<cv::Vec3b>(y);
    for (int x = 0; x < roi.cols; ++x) {
      const double dx = (double(x) - centre.x) / radius, dy = (double(y) - centre.y) / radius, r2 = dx * dx + dy * dy;
      if (r2 > 1.0) continue;
      const double lit = 1.0 - 0.35 * (dx * sun_dir.x + dy * sun_dir.y) - 0.3 * r2;  // sun_dir: where shadows fall
      const double a = std::clamp((1.0 - std::sqrt(r2)) * radius, 0.0, 1.0);      // anti-aliased rim
      const double g = lit * (1.0 + 0.2 * rng.normal());
      for (int k = 0; k < 3; ++k) p[x][k] = cv::saturate_cast<uint8_t>((1 - a) * p[x][k] + a * colour[k] * g);
    }
  }
}

// Darkens img by `factor` where mask is set (a cast shadow).
void darken(cv::Mat& roi, const cv::Mat& mask, double factor) {
  for (int y = 0; y < roi.rows; ++y) {
    cv::Vec3b* p = roi.ptr<cv::Vec3b>(y);
    const uint8_t* m = mask.ptr<uint8_t>(y);
    for (int x = 0; x < roi.cols; ++x) {
      if (!m[x]) continue;
      const double f = 1.0 - (1.0 - factor) * m[x] / 255.0;
      for (int k = 0; k < 3; ++k) p[x][k] = cv::saturate_cast<uint8_t>(p[x][k] * f);
    }
  }
}

}  // namespace

cv::Mat apply_geometric_change(const cv::Mat& bgr, const cv::Mat& valid, const GeometricChangeParams& params,
                               GeometricChangeReport* report) {
  if (bgr.empty() || bgr.type() != CV_8UC3) throw SimError("geometric change needs a CV_8UC3 BGR image");
  if (!valid.empty() && (valid.size() != bgr.size() || valid.type() != CV_8UC1))
    throw SimError("geometric change: the valid mask must be CV_8UC1 of the image size");
  if (!(params.gsd_m > 0.0)) throw SimError("geometric change: ground resolution must be positive");
  if (!(params.strength >= 0.0 && params.strength <= 3.0))
    throw SimError("geometric change strength must be within 0..3");
  GeometricChangeReport rep;
  cv::Mat out = bgr.clone();
  if (params.strength > 0.0) {
    const double gsd = params.gsd_m, s = params.strength;
    const cv::Size size = bgr.size();
    const double area_km2 = size.width * gsd * size.height * gsd / 1e6;
    Rng rng(derive_seed(params.seed, "geometric-change"));
    auto count = [&](double per_km2) { return int(std::lround(per_km2 * area_km2 * s)); };
    auto px = [&](double m) { return m / gsd; };
    auto anywhere = [&] { return cv::Point2d(rng.uniform(0, size.width), rng.uniform(0, size.height)); };
    // One sun for the flight: shadows fall this way, length per metre of object height.
    const double sun_az = rng.uniform(0.0, 2 * kPi), shadow_per_m = rng.uniform(0.5, 1.2);
    const cv::Point2f sun_dir(float(std::cos(sun_az)), float(std::sin(sun_az)));
    // The neighbourhood's colour (what demolished or cleared ground looks like, roughly).
    cv::Mat local_mean;
    {
      const double f = std::clamp(4.0 / px(8.0), 1.0 / 64, 1.0);
      cv::Mat small;
      cv::resize(bgr, small, cv::Size(), f, f, cv::INTER_AREA);
      cv::GaussianBlur(small, small, cv::Size(), 2.0);
      cv::resize(small, local_mean, size, 0, 0, cv::INTER_LINEAR);
    }

    // 1. Field parcels whose content moved: boundaries inside shift, the parcel's edge is a new seam.
    for (int i = 0, n = count(8.0); i < n; ++i) {
      const cv::Point2d c = anywhere();
      const double len = px(rng.uniform(40, 200)), wid = px(rng.uniform(30, 120));
      const double mag = px(rng.uniform(3, 15)), dir = rng.uniform(0, 2 * kPi);
      const cv::Point2f d(float(mag * std::cos(dir)), float(mag * std::sin(dir)));
      if (std::hypot(d.x, d.y) < 1.0) continue;
      const auto poly = rotated_rect(c.x, c.y, len, wid, rng.uniform(0, kPi));
      const cv::Rect r = bounds_of(poly, 1, size);
      if (r.area() == 0) continue;
      // new(p) = old(p - d): the ROI pixel (x, y) samples the original at (x + r.x - d.x, y + r.y - d.y).
      cv::Mat moved;
      const cv::Mat m = (cv::Mat_<double>(2, 3) << 1, 0, double(r.x) - d.x, 0, 1, 0 + double(r.y) - d.y);
      cv::warpAffine(bgr, moved, m, r.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REFLECT);
      cv::Mat mask(r.size(), CV_8UC1, cv::Scalar(0));
      cv::fillConvexPoly(mask, shifted(poly, cv::Point2f(float(-r.x), float(-r.y))), cv::Scalar(255));
      moved.copyTo(out(r), mask);
      GeometricChangeReport::MovedParcel mp;
      for (const auto& p : poly) mp.corners.emplace_back(float(p.x), float(p.y));
      mp.shift_px = d;
      rep.moved.push_back(mp);
    }

    // 2. Buildings demolished (ground of the neighbourhood's colour) and built (roof + shadow).
    for (int i = 0, n = count(10.0); i < n; ++i) {
      const cv::Point2d c = anywhere();
      const double len = px(rng.uniform(10, 35)), wid = px(rng.uniform(8, 20));
      if (wid < 1.0) continue;
      const auto poly = rotated_rect(c.x, c.y, len, wid, rng.uniform(0, kPi));
      const cv::Rect r = bounds_of(poly, 1, size);
      if (r.area() == 0) continue;
      cv::Mat mask(r.size(), CV_8UC1, cv::Scalar(0));
      cv::fillConvexPoly(mask, shifted(poly, cv::Point2f(float(-r.x), float(-r.y))), cv::Scalar(255));
      cv::Mat roi = out(r);
      local_mean(r).copyTo(roi, mask);
      ++rep.buildings_removed;
    }
    const std::array<cv::Vec3f, 5> roofs{{{70, 80, 150}, {115, 115, 118}, {48, 50, 56}, {160, 162, 168}, {60, 90, 140}}};
    for (int i = 0, n = count(20.0); i < n; ++i) {
      const cv::Point2d c = anywhere();
      const double len = px(rng.uniform(8, 30)), wid = px(rng.uniform(7, 18)), height_m = rng.uniform(4, 12);
      if (wid < 1.0) continue;
      const auto poly = rotated_rect(c.x, c.y, len, wid, rng.uniform(0, kPi));
      const cv::Point2f sh = sun_dir * float(px(height_m * shadow_per_m));
      const auto shadow = shifted(poly, sh);
      std::vector<cv::Point> all = poly;
      all.insert(all.end(), shadow.begin(), shadow.end());
      const cv::Rect r = bounds_of(all, 1, size);
      if (r.area() == 0) continue;
      const cv::Point2f o(float(-r.x), float(-r.y));
      cv::Mat roi = out(r), smask(r.size(), CV_8UC1, cv::Scalar(0)), rmask(r.size(), CV_8UC1, cv::Scalar(0));
      std::vector<cv::Point> hull;
      cv::convexHull(shifted(all, o), hull);  // the shadow joins the walls' foot to the roof's shadow
      cv::fillConvexPoly(smask, hull, cv::Scalar(255));
      darken(roi, smask, 0.45);
      cv::fillConvexPoly(rmask, shifted(poly, o), cv::Scalar(255));
      paint(roi, rmask, roofs[size_t(rng.uniform_int(0, int(roofs.size()) - 1))], rng, 0.04);
      ++rep.buildings_added;
    }

    // 3. Trees grown, in rows (hedges, orchards, streets): crowns with their shadows.
    for (int row = 0, n = count(150.0) / 6; row < n; ++row) {
      cv::Point2d c = anywhere();
      const double dir = rng.uniform(0, 2 * kPi), spacing = px(rng.uniform(5, 12));
      for (int k = 0; k < 6; ++k, c += cv::Point2d(spacing * std::cos(dir), spacing * std::sin(dir))) {
        const double radius_m = rng.uniform(2, 6), radius = px(radius_m);
        if (radius < 0.7) continue;
        const cv::Point2f sh = sun_dir * float(px(2.0 * radius_m * shadow_per_m));
        const int m = int(std::ceil(radius + std::hypot(sh.x, sh.y))) + 2;
        const cv::Rect r = cv::Rect(int(c.x) - m, int(c.y) - m, 2 * m + 1, 2 * m + 1) & cv::Rect(cv::Point(0, 0), size);
        if (r.area() == 0) continue;
        const cv::Point centre(int(std::lround(c.x)) - r.x, int(std::lround(c.y)) - r.y);
        cv::Mat roi = out(r), smask(r.size(), CV_8UC1, cv::Scalar(0));
        cv::circle(smask, centre + cv::Point(int(std::lround(sh.x)), int(std::lround(sh.y))), int(std::lround(radius)),
                   cv::Scalar(255), cv::FILLED, cv::LINE_AA);
        darken(roi, smask, 0.5);
        paint_crown(roi, cv::Point2f(float(c.x - r.x), float(c.y - r.y)), radius, sun_dir,
                    cv::Vec3f(float(rng.uniform(35, 55)), float(rng.uniform(70, 100)), float(rng.uniform(40, 60))), rng);
        ++rep.trees_added;
      }
    }

    // 4. Trees cut: dark green spots become the neighbourhood's (lighter) ground.
    for (int i = 0, n = count(80.0), tries = 0; i < n && tries < 20 * n; ++tries) {
      const cv::Point2d c = anywhere();
      const cv::Vec3b v = bgr.at<cv::Vec3b>(int(c.y), int(c.x));
      const double sum = v[0] + v[1] + v[2] + 1e-3, exg = (2.0 * v[1] - v[0] - v[2]) / sum;
      if (!(exg > 0.04 && sum < 3 * 70)) continue;  // dark vegetation: crowns and their shade
      ++i;
      const double radius = px(rng.uniform(3, 8));
      if (radius < 0.7) continue;
      const int m = int(std::ceil(radius)) + 2;
      const cv::Rect r = cv::Rect(int(c.x) - m, int(c.y) - m, 2 * m + 1, 2 * m + 1) & cv::Rect(cv::Point(0, 0), size);
      cv::Mat roi = out(r), mask(r.size(), CV_8UC1, cv::Scalar(0));
      cv::circle(mask, cv::Point(int(std::lround(c.x)) - r.x, int(std::lround(c.y)) - r.y), int(std::max(1.0, std::round(radius))),
                 cv::Scalar(255), cv::FILLED, cv::LINE_AA);
      cv::Mat ground;
      cv::addWeighted(local_mean(r), 1.15, local_mean(r), 0.0, 10.0, ground);
      // Cleared ground: the neighbourhood's colour, lighter, with a little grain.
      for (int y = 0; y < roi.rows; ++y)
        for (int x = 0; x < roi.cols; ++x) {
          const uint8_t a = mask.at<uint8_t>(y, x);
          if (!a) continue;
          const double g = 1.0 + 0.08 * rng.normal(), w = a / 255.0;
          cv::Vec3b& o = roi.at<cv::Vec3b>(y, x);
          const cv::Vec3b gr = ground.at<cv::Vec3b>(y, x);
          for (int k = 0; k < 3; ++k) o[k] = cv::saturate_cast<uint8_t>((1 - w) * o[k] + w * gr[k] * g);
        }
      ++rep.trees_cut;
    }

    // 5. Water standing where there was land (a flooded meadow, a higher reservoir): dark, smooth.
    for (int i = 0, n = count(0.5); i < n; ++i) {
      const cv::Point2d c = anywhere();
      const double a = px(rng.uniform(20, 120)), b = px(rng.uniform(20, 120));
      if (b < 1.0) continue;
      const int m = int(std::ceil(std::max(a, b))) + 2;
      const cv::Rect r = cv::Rect(int(c.x) - m, int(c.y) - m, 2 * m + 1, 2 * m + 1) & cv::Rect(cv::Point(0, 0), size);
      if (r.area() == 0) continue;
      cv::Mat roi = out(r), mask(r.size(), CV_8UC1, cv::Scalar(0));
      cv::ellipse(mask, cv::Point(int(c.x) - r.x, int(c.y) - r.y), cv::Size(int(a), int(b)), rng.uniform(0, 180), 0, 360,
                  cv::Scalar(255), cv::FILLED, cv::LINE_AA);
      paint(roi, mask, cv::Vec3f(float(rng.uniform(55, 75)), float(rng.uniform(55, 70)), float(rng.uniform(35, 50))), rng, 0.02);
      ++rep.floods;
    }

    if (!valid.empty()) bgr.copyTo(out, ~(valid > 0));  // no imagery stays no imagery
  }
  if (report && params.strength > 0.0) {  // full-image passes: only when someone reads them
    cv::Mat diff, changed;
    cv::absdiff(out, bgr, diff);
    cv::cvtColor(diff, diff, cv::COLOR_BGR2GRAY);
    changed = diff > 8;
    if (!valid.empty()) changed &= valid > 0;
    const double n_valid = valid.empty() ? double(bgr.total()) : double(cv::countNonZero(valid));
    rep.changed_fraction = n_valid > 0 ? cv::countNonZero(changed) / n_valid : 0.0;
  }
  if (report) *report = rep;
  return out;
}

maps::GeoRaster changed_world(const maps::GeoRaster& imagery, double geometric_change, double season, uint64_t seed,
                              GeometricChangeReport* report) {
  maps::GeoRaster r = imagery;
  if (report) *report = {};
  if (geometric_change > 0.0) {
    const GeometricChangeParams gp{geometric_change, derive_seed(seed, "geometric-change"), r.native_gsd_m()};
    r = r.with_image(apply_geometric_change(r.image(), r.valid_mask(), gp, report));
  }
  if (season > 0.0) {
    SeasonParams sp;
    sp.strength = season;
    sp.seed = derive_seed(seed, "season");
    sp.gsd_m = r.native_gsd_m();
    r = r.with_image(apply_season(r.image(), r.valid_mask(), sp));
  }
  return r;
}

}  // namespace orthonav::sim
