// Geometric change of the camera's world (issue #11): content moved, built, demolished, grown, cut
// and flooded on the bundled Ftan orthophoto — what changes, that moved parcels really carry their
// content along, determinism, untouched no-data, bad input.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstdio>
#include <vector>

#include "maps/geo_raster.hpp"
#include "sim/geometric_change.hpp"
#include "sim/sim_error.hpp"
#include "vision_test_support.hpp"

using namespace orthonav;
using namespace orthonav::sim;

namespace {

const maps::GeoRaster& ftan() { return vision::vtest::ftan_map(); }

// Median over the mask of |a(p) - b(p - shift)| (grey levels), p on the mask.
double median_abs_diff(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask, cv::Point2f shift) {
  cv::Mat ga, gb;
  cv::cvtColor(a, ga, cv::COLOR_BGR2GRAY);
  cv::cvtColor(b, gb, cv::COLOR_BGR2GRAY);
  std::vector<int> d;
  for (int y = 0; y < mask.rows; ++y)
    for (int x = 0; x < mask.cols; ++x) {
      if (!mask.at<uint8_t>(y, x)) continue;
      const int xs = int(std::lround(double(x) - shift.x)), ys = int(std::lround(double(y) - shift.y));
      if (xs < 0 || ys < 0 || xs >= gb.cols || ys >= gb.rows) continue;
      d.push_back(std::abs(int(ga.at<uint8_t>(y, x)) - int(gb.at<uint8_t>(ys, xs))));
    }
  if (d.empty()) return -1.0;
  std::nth_element(d.begin(), d.begin() + long(d.size() / 2), d.end());
  return d[d.size() / 2];
}

}  // namespace

TEST(GeometricChange, ChangesContentAndMovesParcelsWithTheirContent) {
  const cv::Rect crop(2500, 2000, 3000, 3000);  // 1.2 km square inside the imagery
  const cv::Mat img = ftan().image()(crop).clone(), valid = ftan().valid_mask()(crop).clone();
  const GeometricChangeParams params{1.0, 42, ftan().native_gsd_m()};
  GeometricChangeReport rep;
  const cv::Mat out = apply_geometric_change(img, valid, params, &rep);
  std::printf("[sim] geometric change on %dx%d px at %.2f m: %zu parcels moved, %d buildings added, %d removed, "
              "%d trees grown, %d cut, %d floods, %.1f %% of the imagery changed\n",
              img.cols, img.rows, params.gsd_m, rep.moved.size(), rep.buildings_added, rep.buildings_removed,
              rep.trees_added, rep.trees_cut, rep.floods, 100 * rep.changed_fraction);
  EXPECT_GT(rep.moved.size(), 0u);
  EXPECT_GT(rep.buildings_added, 0);
  EXPECT_GT(rep.buildings_removed, 0);
  EXPECT_GT(rep.trees_added, 0);
  EXPECT_GT(rep.trees_cut, 0);
  EXPECT_GT(rep.floods, 0);
  EXPECT_GT(rep.changed_fraction, 0.01);
  EXPECT_LT(rep.changed_fraction, 0.30);  // change, not a different place

  // The most textured parcel moved by at least 4 px, inside the imagery: in it the new image is the old one moved
  // by the shift, not the old one in place.
  cv::Mat grey;
  cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
  const GeometricChangeReport::MovedParcel* best = nullptr;
  cv::Mat mask, best_mask;
  double best_std = 0.0;
  for (const auto& parcel : rep.moved) {
    if (std::hypot(parcel.shift_px.x, parcel.shift_px.y) < 4.0) continue;
    mask = cv::Mat(img.size(), CV_8UC1, cv::Scalar(0));
    std::vector<cv::Point> poly;
    for (const auto& c : parcel.corners) poly.emplace_back(int(c.x), int(c.y));
    cv::fillConvexPoly(mask, poly, cv::Scalar(255));
    cv::erode(mask, mask, cv::Mat(), cv::Point(-1, -1), 3);
    // Inside the imagery, with the source it moved from too (no-data would look unchanged).
    cv::Mat source_area;
    cv::dilate(mask, source_area, cv::Mat(), cv::Point(-1, -1), int(std::ceil(std::hypot(parcel.shift_px.x, parcel.shift_px.y))) + 2);
    if (cv::countNonZero(mask) < 1000 || cv::countNonZero(source_area & ~valid) > 0) continue;
    cv::Scalar mean, sd;
    cv::meanStdDev(grey, mean, sd, mask);
    if (sd[0] > best_std) best_std = sd[0], best = &parcel, best_mask = mask.clone();
  }
  ASSERT_NE(best, nullptr);
  const auto* it = best;
  mask = best_mask;
  const double moved = median_abs_diff(out, img, mask, it->shift_px);
  const double in_place = median_abs_diff(out, img, mask, {0.0f, 0.0f});
  std::printf("[sim] parcel moved by (%.1f, %.1f) px (grey std %.0f): median |new - old shifted| %.1f, "
              "|new - old in place| %.1f\n", it->shift_px.x, it->shift_px.y, best_std, moved, in_place);
  EXPECT_LE(moved, 6.0);  // sub-pixel shifts are interpolated
  EXPECT_GT(in_place, 3.0 * moved + 5.0);

  // Deterministic for a seed, different for another, nothing at strength 0.
  EXPECT_EQ(cv::norm(out, apply_geometric_change(img, valid, params), cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(out, apply_geometric_change(img, valid, {1.0, 43, params.gsd_m}), cv::NORM_L1), 0.0);
  EXPECT_EQ(cv::norm(img, apply_geometric_change(img, {}, {0.0, 42, params.gsd_m}), cv::NORM_INF), 0.0);
}

TEST(GeometricChange, LeavesNoDataAloneAndRefusesBadInput) {
  cv::Mat img(400, 500, CV_8UC3);
  cv::randu(img, cv::Scalar::all(40), cv::Scalar::all(200));
  cv::Mat valid(img.size(), CV_8UC1, cv::Scalar(255));
  valid(cv::Rect(0, 0, 250, 400)).setTo(0);
  GeometricChangeReport rep;
  const cv::Mat out = apply_geometric_change(img, valid, {3.0, 5, 1.0}, &rep);
  EXPECT_EQ(cv::norm(out(cv::Rect(0, 0, 250, 400)), img(cv::Rect(0, 0, 250, 400)), cv::NORM_INF), 0.0);
  EXPECT_GT(rep.changed_fraction, 0.0);
  EXPECT_THROW(apply_geometric_change(cv::Mat(), {}, {1.0, 1, 1.0}), SimError);
  EXPECT_THROW(apply_geometric_change(cv::Mat(10, 10, CV_8UC1), {}, {1.0, 1, 1.0}), SimError);
  EXPECT_THROW(apply_geometric_change(img, cv::Mat(3, 3, CV_8UC1), {1.0, 1, 1.0}), SimError);
  EXPECT_THROW(apply_geometric_change(img, {}, {1.0, 1, 0.0}), SimError);
  EXPECT_THROW(apply_geometric_change(img, {}, {4.0, 1, 1.0}), SimError);
  EXPECT_THROW(apply_geometric_change(img, {}, {std::nan(""), 1, 1.0}), SimError);
}
