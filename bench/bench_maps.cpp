// Cost of the geo core and of cutting map windows (what the matcher pays per keyframe).
// Run: build/bin/bench_maps
#include <benchmark/benchmark.h>

#include "geo/geo.hpp"
#include "maps/geo_raster.hpp"

using namespace orthonav;

namespace {
const maps::GeoRaster& ftan() {
  static const maps::GeoRaster map =
      maps::GeoRaster::open(std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif");
  return map;
}
}  // namespace

static void BM_LocalFrameRoundTrip(benchmark::State& state) {
  const geo::LocalFrame frame({46.7951, 10.2454, 1650.0});
  Eigen::Vector3d p(1234.5, -987.6, -400.0);
  for (auto _ : state) {
    const geo::LatLonAlt lla = frame.from_ned(p);
    p = frame.to_ned(lla);
    benchmark::DoNotOptimize(p);
  }
}
BENCHMARK(BM_LocalFrameRoundTrip);

static void BM_MapWindow(benchmark::State& state) {
  const auto& map = ftan();
  const int size = static_cast<int>(state.range(0));
  const double gsd = static_cast<double>(state.range(1)) / 100.0;
  maps::WindowRequest req{map.bounds().center(), gsd, 0.3, size, size};
  for (auto _ : state) {
    auto w = map.window(req);
    benchmark::DoNotOptimize(w.image.data);
  }
  state.SetLabel(std::to_string(size) + " px at " + std::to_string(gsd).substr(0, 4) + " m/px");
}
BENCHMARK(BM_MapWindow)->Args({512, 41})->Args({1024, 41})->Args({512, 100})->Unit(benchmark::kMillisecond);

BENCHMARK_MAIN();
