// Vision benchmark, one core (cv::setNumThreads(1)): VO ms/frame at 1280x720, satellite match
// ms/keyframe, and the matcher comparison on the real cross-date NAIP imagery against the naive
// baseline and the other candidates measured before choosing (hit rate, false-fix rate, error, time).
//   bench_vision                 table + timings
//   bench_vision --trials=N      trials per year pair (default 4; 12 cross pairs, 4 same-epoch)
//   bench_vision --no-table      timings only
#include <benchmark/benchmark.h>
#include <time.h>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <random>
#include <string>

#include "../tests/vision_test_support.hpp"
#include "maps/geo_raster.hpp"
#include "vision/camera_geometry.hpp"
#include "vision/cpu_matcher.hpp"
#include "vision/field_pipeline.hpp"
#include "vision/synthetic_view.hpp"
#include "vision/visual_odometry.hpp"

using namespace orthonav;
using namespace orthonav::vision;
using namespace orthonav::vision::vtest;

namespace {

const std::string kNaip = std::string(ORTHONAV_SHARED_DIR) + "/data/naip_nd_2009_2020_4dates/m_4709963_se_14_1_";
const char* kDates[] = {"20090818", "20120731", "20160816", "20200831"};
const int kYears[] = {2009, 2012, 2016, 2020};

double thread_cpu_ms() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return double(t.tv_sec) * 1e3 + double(t.tv_nsec) * 1e-6;
}

const maps::GeoRaster& naip(int i) {
  static std::vector<maps::GeoRaster> r = [] {
    std::vector<maps::GeoRaster> v;
    for (const char* d : kDates) v.push_back(maps::GeoRaster::open(kNaip + d + ".tif"));
    return v;
  }();
  return r[size_t(i)];
}

const maps::GeoRaster& ftan() {
  static const maps::GeoRaster r = maps::GeoRaster::open(std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif");
  return r;
}

// Candidate: dense NCC on (zero-mean, unit-variance) intensity through the same pipeline.
class IntensityExtractor final : public FieldExtractor {
 public:
  bool extract(const cv::Mat& g, const cv::Mat& valid, double, FeatureField& out, std::string&) const override {
    cv::Mat f, v = valid > 0;
    g.convertTo(f, CV_32F, 1 / 255.0);
    cv::erode(v, v, cv::Mat(), cv::Point(-1, -1), 2);
    cv::Scalar m, s;
    cv::meanStdDev(f, m, s, v);
    f = (f - m[0]) / (s[0] + 1e-3) * 0.5;
    f.setTo(0, ~v);
    out.data = f, out.valid = v, out.mean_weight = 1.0;
    return true;
  }
};

class IntensityMatcher final : public SatelliteMatcher {
 public:
  std::string name() const override { return "intensity-ncc"; }
  SatelliteFix match(const MatchRequest& r, const maps::MapSource& m) override {
    return run_field_pipeline(r, m, CpuMatcherOptions{}, IntensityExtractor{}, name());
  }
};

// Candidate: SIFT on the orthorectified frame (rotation and scale removed) vs the window, ratio
// 0.8, RANSAC similarity, rotation/scale consistent with the prior.
class OrthoSiftMatcher final : public SatelliteMatcher {
 public:
  std::string name() const override { return "ortho-sift"; }
  SatelliteFix match(const MatchRequest& r, const maps::MapSource& map) override {
    SatelliteFix f;
    f.t_frame_s = r.t_frame_s;
    geo::CameraModel cam;
    std::string why;
    if (!prepare_request(r, cam, why)) return f;
    const GroundProjector proj(cam, r.attitude, r.height_agl_m);
    double ext = 0;
    for (const auto& p : proj.footprint_en_m(8)) ext = std::max(ext, p.norm());
    const double gsd = std::max({map.native_gsd_m(), proj.nadir_gsd_m(), 2 * ext / 400.0});
    const OrthoImage o = orthorectify(r.image, proj, gsd, 800);
    const double rad = search_radius_m(r, 30.0);
    const int side = int(std::ceil(2 * (ext + rad) / gsd)) + 4;
    const maps::MapWindow w = map.window({r.predicted, gsd, 0, side, side});
    if (o.empty()) return f;
    auto sift = cv::SIFT::create(4000);
    std::vector<cv::KeyPoint> kq, km;
    cv::Mat dq, dm, v;
    cv::erode(o.valid, v, cv::Mat(), cv::Point(-1, -1), 3);
    sift->detectAndCompute(o.image, v, kq, dq);
    sift->detectAndCompute(to_grey8(w.image), w.valid, km, dm);
    if (kq.size() < 4 || km.size() < 4) return f;
    std::vector<std::vector<cv::DMatch>> knn;
    cv::BFMatcher(cv::NORM_L2).knnMatch(dq, dm, knn, 2);
    std::vector<cv::Point2f> a, b;
    for (const auto& m : knn)
      if (m.size() == 2 && m[0].distance < 0.8 * m[1].distance)
        a.push_back(kq[size_t(m[0].queryIdx)].pt), b.push_back(km[size_t(m[0].trainIdx)].pt);
    if (a.size() < 4) return f;
    std::vector<unsigned char> inl;
    const cv::Mat A = cv::estimateAffinePartial2D(a, b, inl, cv::RANSAC, 2.0, 4000);
    int n = 0;
    for (auto x : inl) n += x;
    if (A.empty() || n < 8) return f;
    const double sc = std::sqrt(std::abs(cv::determinant(A(cv::Rect(0, 0, 2, 2)))));
    const double rot = std::atan2(A.at<double>(1, 0), A.at<double>(0, 0)) * 180 / M_PI;
    if (std::abs(sc - 1) > 0.1 || std::abs(rot) > 6) return f;
    const Eigen::Vector2d p0 = o.en_m_to_pixel({0, 0});
    f.position = w.pixel_to_latlon(A.at<double>(0, 0) * p0.x() + A.at<double>(0, 1) * p0.y() + A.at<double>(0, 2),
                                   A.at<double>(1, 0) * p0.x() + A.at<double>(1, 1) * p0.y() + A.at<double>(1, 2));
    f.cov_ne_m2 = Eigen::Matrix2d::Identity() * 25.0;
    f.ok = true;
    return f;
  }
};

struct Row {
  RateCounter cross, same, wrong;
  double cpu_ms = 0;
  int calls = 0;
};

void print_table(int trials) {
  cv::setNumThreads(1);
  std::vector<std::pair<std::string, std::unique_ptr<SatelliteMatcher>>> ms;
  ms.emplace_back("structure (default)", std::make_unique<CpuSatelliteMatcher>());
  ms.emplace_back("naive SIFT baseline", std::make_unique<NaiveSiftMatcher>());
  ms.emplace_back("ortho-SIFT candidate", std::make_unique<OrthoSiftMatcher>());
  ms.emplace_back("intensity-NCC candidate", std::make_unique<IntensityMatcher>());
  std::map<std::string, Row> rows;
  const auto cam = test_camera();
  std::mt19937 rng(777);
  auto run_all = [&](const Trial& t, int map_i, int kind) {
    for (auto& [name, m] : ms) {
      const double t0 = thread_cpu_ms();
      const SatelliteFix f = m->match(t.request, naip(map_i));
      Row& r = rows[name];
      r.cpu_ms += thread_cpu_ms() - t0;
      ++r.calls;
      (kind == 0 ? r.cross : kind == 1 ? r.same : r.wrong).add(f, t.truth, 20.0, kind == 2);
    }
  };
  for (int q = 0; q < 4; ++q)
    for (int mp = 0; mp < 4; ++mp)
      for (int i = 0; i < trials; ++i) {
        run_all(make_trial(naip(q), cam, rng, TrialOptions{}), mp, q == mp ? 1 : 0);
        if (q != mp && i == 0) {  // one wrong-prior trial per cross pair
          TrialOptions o;
          o.wrong_prior_min_m = 700.0;
          run_all(make_trial(naip(q), cam, rng, o), mp, 2);
        }
      }
  std::printf("\nNAIP North Dakota, 5 m, camera rendered from one year and matched against another "
              "(yaw error 3 deg, tilt 2 deg, prior sigma 50 m, heading random)\n");
  std::printf("%-26s | %-28s | %-28s | %-16s | %s\n", "matcher", "cross-date hit / false", "same-epoch hit / false",
              "wrong prior acc.", "cpu ms/keyframe");
  for (auto& [name, m] : ms) {
    const Row& r = rows[name];
    auto cell = [](const RateCounter& c) {
      char b[64];
      std::snprintf(b, sizeof b, "%3d/%-3d %3.0f%% / %d (%.0f%%) %4.1fm", c.hits, c.trials, 100 * c.hit_rate(), c.false_fixes,
                    c.trials ? 100.0 * c.false_fixes / c.trials : 0.0, c.median_error());
      return std::string(b);
    };
    std::printf("%-26s | %-28s | %-28s | %3d/%-3d accepted | %7.1f\n", name.c_str(), cell(r.cross).c_str(), cell(r.same).c_str(),
                r.wrong.accepted, r.wrong.trials, r.cpu_ms / std::max(1, r.calls));
  }
  std::printf("(hit = accepted within 20 m; false = accepted further off; error = median of accepted; "
              "wrong prior = truth 700-1000 m outside the claimed 50 m: every acceptance is false)\n\n");
}

// ---- timings ----

void BM_VisualOdometry_1280x720(benchmark::State& state) {
  cv::setNumThreads(1);
  const auto cam = test_camera(1280, 720, 1100.0);
  std::vector<cv::Mat> frames;
  geo::LatLon p = geo::destination(ftan().bounds().center(), 225.0, 600.0);
  for (int i = 0; i < 12; ++i) {
    frames.push_back(render_view(ftan(), cam, {p, {0.05, 0.03, 0.5}, 300.0}));
    p = geo::destination(p, 28.6, 8.3);
  }
  VisualOdometry vo(cam);
  std::size_t i = 0;
  double t = 0;
  int valid = 0;
  for (auto _ : state) {
    const VoResult r = vo.process({t, frames[i % frames.size()], {0.05, 0.03, 0.5}, 300.0});
    valid += r.valid;
    t += 1.0 / 3.0;
    if (++i % frames.size() == 0) vo.reset();
    benchmark::DoNotOptimize(r);
  }
  state.counters["valid_frac"] = double(valid) / double(std::max<std::size_t>(1, i));
}
BENCHMARK(BM_VisualOdometry_1280x720)->Unit(benchmark::kMillisecond)->MeasureProcessCPUTime();

template <class M>
void match_bench(benchmark::State& state, double prior_sigma_m) {
  cv::setNumThreads(1);
  M m;
  const auto cam = test_camera();
  std::mt19937 rng(5);
  TrialOptions o;
  o.prior_sigma_m = prior_sigma_m;
  std::vector<Trial> trials;
  for (int i = 0; i < 8; ++i) trials.push_back(make_trial(naip(3), cam, rng, o));
  std::size_t i = 0;
  int ok = 0;
  for (auto _ : state) {
    const SatelliteFix f = m.match(trials[i++ % trials.size()].request, naip(1));
    ok += f.ok;
    benchmark::DoNotOptimize(f);
  }
  state.counters["fix_frac"] = double(ok) / double(std::max<std::size_t>(1, i));
}
void BM_Match_Structure_Sigma50(benchmark::State& s) { match_bench<CpuSatelliteMatcher>(s, 50.0); }
void BM_Match_Structure_Sigma150(benchmark::State& s) { match_bench<CpuSatelliteMatcher>(s, 150.0); }
void BM_Match_NaiveSift_Sigma50(benchmark::State& s) { match_bench<NaiveSiftMatcher>(s, 50.0); }
BENCHMARK(BM_Match_Structure_Sigma50)->Unit(benchmark::kMillisecond)->MeasureProcessCPUTime();
BENCHMARK(BM_Match_Structure_Sigma150)->Unit(benchmark::kMillisecond)->MeasureProcessCPUTime();
BENCHMARK(BM_Match_NaiveSift_Sigma50)->Unit(benchmark::kMillisecond)->MeasureProcessCPUTime()->Iterations(8);

}  // namespace

int main(int argc, char** argv) {
  int trials = 4;
  bool table = true;
  std::vector<char*> rest{argv[0]};
  for (int i = 1; i < argc; ++i) {
    if (std::strncmp(argv[i], "--trials=", 9) == 0) trials = std::max(1, std::atoi(argv[i] + 9));
    else if (std::strcmp(argv[i], "--no-table") == 0) table = false;
    else rest.push_back(argv[i]);
  }
  if (table) print_table(trials);
  int n = int(rest.size());
  benchmark::Initialize(&n, rest.data());
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
