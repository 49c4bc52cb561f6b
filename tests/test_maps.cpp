// Georeferenced map source: GeoTIFF in any CRS and plain images with world files, exact
// pixel <-> lat/lon, windows at a requested resolution and rotation, clear errors for bad files; the
// map's stated accuracy from its metadata to the filter's reference sigma.
#include <gtest/gtest.h>

#include <gdal_priv.h>
#include <ogr_spatialref.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <filesystem>
#include <fstream>
#include <iomanip>

#include "geo/geo.hpp"
#include "maps/geo_raster.hpp"
#include "maps/mbtiles.hpp"
#include "maps/tile_import.hpp"
#include "maps/tiled_map.hpp"
#include "pipeline/nav_pipeline.hpp"
#include "temp_dir_support.hpp"

namespace fs = std::filesystem;
using namespace orthonav;

namespace {

const fs::path kTempRoot = test_support::temp_root("test_maps");
[[maybe_unused]] const auto* const kCleanup =
    ::testing::AddGlobalTestEnvironment(new test_support::TempCleanup(kTempRoot));

const std::string kFtan = std::string(ORTHONAV_SOURCE_DIR) + "/data/swissimage_ftan/ftan_0p41m.tif";

fs::path temp_dir() {
  const fs::path d = kTempRoot / "maps";
  fs::create_directories(d);
  return d;
}

// A 1 m UTM-32N raster, 600x600 px, upper-left corner at (easting, northing), with a bright dot
// at pixel centre (dot_col, dot_row). Returns the image written.
cv::Mat write_utm_geotiff(const fs::path& file, double easting, double northing, int dot_col, int dot_row) {
  GDALAllRegister();
  cv::Mat img(600, 600, CV_8UC3, cv::Scalar(40, 60, 50));
  cv::circle(img, {dot_col, dot_row}, 3, cv::Scalar(255, 255, 255), cv::FILLED);
  GDALDriver* drv = GetGDALDriverManager()->GetDriverByName("GTiff");
  GDALDataset* ds = drv->Create(file.c_str(), 600, 600, 3, GDT_Byte, nullptr);
  double gt[6] = {easting, 1.0, 0.0, northing, 0.0, -1.0};
  ds->SetGeoTransform(gt);
  OGRSpatialReference srs;
  srs.importFromEPSG(32632);
  ds->SetSpatialRef(&srs);
  std::vector<cv::Mat> bgr;
  cv::split(img, bgr);
  for (int b = 0; b < 3; ++b)
    EXPECT_EQ(ds->GetRasterBand(b + 1)->RasterIO(GF_Write, 0, 0, 600, 600, bgr[2 - b].data, 600, 600, GDT_Byte, 0, 0),
              CE_None);
  GDALClose(ds);
  return img;
}

// Lat/lon of a UTM-32N coordinate, via OGR, independently of GeoRaster.
geo::LatLon utm_to_latlon(double e, double n) {
  OGRSpatialReference utm, wgs;
  utm.importFromEPSG(32632);
  wgs.SetWellKnownGeogCS("WGS84");
  wgs.SetAxisMappingStrategy(OAMS_TRADITIONAL_GIS_ORDER);
  std::unique_ptr<OGRCoordinateTransformation> t(OGRCreateCoordinateTransformation(&utm, &wgs));
  t->Transform(1, &e, &n);
  return {n, e};
}

cv::Point2d bright_centroid(const cv::Mat& bgr) {
  cv::Mat grey;
  cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
  cv::Mat f;
  grey.convertTo(f, CV_64F);
  f = cv::max(f - 128.0, 0.0);
  const cv::Moments m = cv::moments(f);
  return {m.m10 / m.m00, m.m01 / m.m00};
}

}  // namespace

TEST(GeoRaster, BundledFtanOrthophoto) {
  const auto map = maps::GeoRaster::open(kFtan);
  EXPECT_EQ(map.image().cols, 8960);
  EXPECT_EQ(map.image().rows, 7808);
  // Web-mercator 0.597 m pixels are 0.409 m on the ground at 46.8 N.
  EXPECT_NEAR(map.native_gsd_m(), 0.5971643 * std::cos(46.795 * M_PI / 180), 2e-3);
  const auto b = map.bounds();
  EXPECT_NEAR(b.min_lon_deg, 10.22141, 1e-4);
  EXPECT_NEAR(b.max_lat_deg, 46.80946, 1e-4);
  EXPECT_TRUE(map.has_imagery_at(b.center()));
  EXPECT_FALSE(map.has_imagery_at({b.max_lat_deg - 1e-5, b.min_lon_deg + 1e-5}));  // nodata corner
  EXPECT_FALSE(map.has_imagery_at({0.0, 0.0}));
  // The raster's upper-left corner is the corner of pixel (0,0): its centre sits at (-0.5, -0.5) from it.
  const cv::Point2d corner = map.pixel_at(map.latlon_at({-0.5, -0.5}));
  EXPECT_NEAR(corner.x, -0.5, 1e-6);
  const cv::Point2d p(4321.25, 1234.75);
  const cv::Point2d back = map.pixel_at(map.latlon_at(p));
  EXPECT_NEAR(back.x, p.x, 1e-6);
  EXPECT_NEAR(back.y, p.y, 1e-6);
}

TEST(GeoRaster, DecimatedReadKeepsGeoreference) {
  const auto full = maps::GeoRaster::open(kFtan);
  const auto coarse = maps::GeoRaster::open(kFtan, maps::RasterOpenOptions{2.0, ""});
  EXPECT_NEAR(coarse.native_gsd_m(), 2.0, 0.1);
  const geo::LatLon c = full.bounds().center();
  const cv::Point2d pf = full.pixel_at(c), pc = coarse.pixel_at(c);
  const double sx = double(coarse.image().cols) / full.image().cols;
  const double sy = double(coarse.image().rows) / full.image().rows;
  EXPECT_NEAR((pf.x + 0.5) * sx - 0.5, pc.x, 1e-6);
  EXPECT_NEAR((pf.y + 0.5) * sy - 0.5, pc.y, 1e-6);
}

TEST(GeoRaster, CuttingWindowsLeavesTheMapUntouched) {
  // Regression: a coarse window used to blur the map's own pixels in place, so every match degraded
  // the map a little more and a region searched often stopped matching at all.
  const auto map = maps::GeoRaster::open(kFtan);
  const cv::Mat before = map.image().clone();
  const maps::WindowRequest req{map.bounds().center(), 2.4, 0.0, 600, 600};
  const maps::MapWindow first = map.window(req);
  for (int i = 0; i < 3; ++i) map.window(req);
  const maps::MapWindow again = map.window(req);
  EXPECT_EQ(cv::norm(map.image(), before, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(first.image, again.image, cv::NORM_INF), 0.0);
  EXPECT_GT(first.valid_fraction, 0.99);
}

TEST(GeoRaster, UtmGeoTiffWindowsNorthUpAndRotated) {
  const fs::path file = temp_dir() / "utm.tif";
  const double e0 = 580000.0, n0 = 5180000.0;
  write_utm_geotiff(file, e0, n0, 350, 250);
  const auto map = maps::GeoRaster::open(file.string());
  EXPECT_NEAR(map.native_gsd_m(), 1.0, 2e-3);  // UTM scale factor near the central meridian
  const geo::LatLon dot = utm_to_latlon(e0 + 350.5, n0 - 250.5);
  const cv::Point2d px = map.pixel_at(dot);
  EXPECT_NEAR(px.x, 350.0, 1e-6);
  EXPECT_NEAR(px.y, 250.0, 1e-6);

  // North-up window centred on the dot: the dot lands on the centre pixel.
  maps::WindowRequest req{dot, 0.5, 0.0, 201, 201};
  auto w = map.window(req);
  ASSERT_GT(w.valid_fraction, 0.99);
  cv::Point2d c = bright_centroid(w.image);
  EXPECT_NEAR(c.x, 100.0, 0.3);
  EXPECT_NEAR(c.y, 100.0, 0.3);

  // Window centred 40 m west of the dot with "up" pointing east: the dot appears 80 px above centre.
  const geo::LatLon west = geo::destination(dot, 270.0, 40.0);
  req = {west, 0.5, M_PI / 2, 201, 201};
  w = map.window(req);
  c = bright_centroid(w.image);
  EXPECT_NEAR(c.x, 100.0, 0.5);
  EXPECT_NEAR(c.y, 20.0, 0.5);
  const Eigen::Vector2d predicted = w.latlon_to_pixel(dot);
  EXPECT_NEAR(predicted.x(), c.x, 0.5);
  EXPECT_NEAR(predicted.y(), c.y, 0.5);
  const geo::LatLon round = w.pixel_to_latlon(predicted.x(), predicted.y());
  EXPECT_LT(geo::distance_m(round, dot), 1e-3);

  // Outside the map: an empty valid mask, no exception.
  w = map.window({{0.0, 0.0}, 1.0, 0.0, 64, 64});
  EXPECT_EQ(w.valid_fraction, 0.0);
}

TEST(GeoRaster, PlainImageWithWorldFile) {
  const fs::path dir = temp_dir();
  const double e0 = 580000.0, n0 = 5180000.0;
  cv::Mat img(300, 400, CV_8UC3, cv::Scalar(30, 30, 30));
  cv::circle(img, {120, 80}, 3, cv::Scalar(255, 255, 255), cv::FILLED);
  ASSERT_TRUE(cv::imwrite((dir / "ortho.png").string(), img));
  // World file: pixel sizes, rotations, then the CENTRE of the upper-left pixel.
  std::ofstream(dir / "ortho.pgw") << std::setprecision(12) << "2.0\n0.0\n0.0\n-2.0\n" << e0 + 1.0 << "\n" << n0 - 1.0 << "\n";

  EXPECT_THROW(
      {
        try {
          maps::GeoRaster::open((dir / "ortho.png").string());
        } catch (const maps::MapError& e) {
          EXPECT_NE(std::string(e.what()).find("coordinate reference system"), std::string::npos) << e.what();
          throw;
        }
      },
      maps::MapError);
  const auto map = maps::GeoRaster::open((dir / "ortho.png").string(), maps::RasterOpenOptions{0.0, "EPSG:32632"});
  const geo::LatLon dot = utm_to_latlon(e0 + 2.0 * 120 + 1.0, n0 - 2.0 * 80 - 1.0);
  const cv::Point2d px = map.pixel_at(dot);
  EXPECT_NEAR(px.x, 120.0, 1e-6);
  EXPECT_NEAR(px.y, 80.0, 1e-6);
}

TEST(GeoRaster, CorruptOrMissingFilesGiveClearErrors) {
  const fs::path dir = temp_dir();
  std::ofstream(dir / "garbage.tif") << "this is not a tiff at all";
  for (const fs::path& p : {dir / "garbage.tif", dir / "missing.tif"}) {
    try {
      maps::GeoRaster::open(p.string());
      FAIL() << "expected MapError for " << p;
    } catch (const maps::MapError& e) {
      EXPECT_NE(std::string(e.what()).find(p.string()), std::string::npos) << e.what();
    }
  }
  // A truncated real GeoTIFF: header intact, pixel data cut off.
  const fs::path full = dir / "full.tif";
  write_utm_geotiff(full, 580000.0, 5180000.0, 10, 10);
  std::ifstream in(full, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), {});
  std::ofstream(dir / "cut.tif", std::ios::binary) << bytes.substr(0, bytes.size() / 3);
  EXPECT_THROW(maps::GeoRaster::open((dir / "cut.tif").string()), maps::MapError);
}

namespace {
void set_gdal_item(const fs::path& file, const char* value) {
  GDALDataset* ds = static_cast<GDALDataset*>(GDALOpen(file.c_str(), GA_Update));
  ASSERT_NE(ds, nullptr);
  ds->SetMetadataItem(maps::kAccuracyGdalItem, value);
  GDALClose(ds);
}
}  // namespace

TEST(MapAccuracy, TheStatedAccuracyTravelsFromTheRasterThroughTheStoreToTheFilter) {
  // GIVEN a GeoTIFF whose metadata states CE90 4.5 m (gdal_edit.py -mo ORTHONAV_ACCURACY_CE90_M=4.5)
  const fs::path tif = temp_dir() / "stated.tif";
  write_utm_geotiff(tif, 580000.0, 5184000.0, 300, 300);
  set_gdal_item(tif, "4.5");
  // THEN both raster readers report it...
  EXPECT_EQ(maps::GeoRaster::open(tif.string()).stated_accuracy_ce90_m(), 4.5);
  EXPECT_EQ(maps::open_tiled_map(tif.string())->stated_accuracy_ce90_m(), 4.5);
  // ...an import copies it into the store's metadata, and the store reports it
  const fs::path store_path = temp_dir() / "stated.mbtiles";
  fs::remove(store_path);
  {
    maps::MbtilesStore store(store_path.string(), maps::MbtilesStore::Mode::kReadWrite);
    maps::import_raster(tif.string(), store);
    EXPECT_EQ(*store.metadata(maps::kAccuracyMetadataKey), "4.500");
  }
  const auto tiled = maps::open_tiled_map(store_path.string());
  EXPECT_EQ(tiled->stated_accuracy_ce90_m(), 4.5);
  // ...and the filter's reference sigma is it as a per-axis sigma: 4.5 / sqrt(-2 ln 0.1) = 2.097 m
  const pipeline::PipelineConfig pc;
  EXPECT_NEAR(pipeline::map_reference_sigma_m(pc, *tiled), 2.0970, 1e-4);
  // An operator's value on import wins over the raster's
  {
    maps::MbtilesStore store(store_path.string(), maps::MbtilesStore::Mode::kReadWrite);
    maps::ImportOptions o;
    o.accuracy_ce90_m = 7.0;
    maps::import_raster(tif.string(), store, o);
  }
  EXPECT_EQ(maps::open_tiled_map(store_path.string())->stated_accuracy_ce90_m(), 7.0);
  // A map that states nothing gets the configured default
  const fs::path plain = temp_dir() / "plain.tif";
  write_utm_geotiff(plain, 580000.0, 5184000.0, 300, 300);
  const maps::GeoRaster unstated = maps::GeoRaster::open(plain.string());
  EXPECT_FALSE(unstated.stated_accuracy_ce90_m().has_value());
  EXPECT_EQ(pipeline::map_reference_sigma_m(pc, unstated), pc.map_reference_sigma_m);
}

TEST(MapAccuracy, AnImplausibleStatedAccuracyIsRefusedWithWhatToFix) {
  // A raster or a store whose stated accuracy is not a distance in (0, 1000) m does not open: the
  // message names the file, the value and the option that sets it
  const fs::path tif = temp_dir() / "bad_stated.tif";
  write_utm_geotiff(tif, 580000.0, 5184000.0, 300, 300);
  for (const char* bad : {"-3", "abc", "5 m", "1e9", "nan"}) {
    set_gdal_item(tif, bad);
    try {
      maps::GeoRaster::open(tif.string());
      ADD_FAILURE() << "opened with a stated accuracy of " << bad;
    } catch (const maps::MapError& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("bad_stated.tif"), std::string::npos) << what;
      EXPECT_NE(what.find(bad), std::string::npos) << what;
      EXPECT_NE(what.find("--accuracy-ce90-m"), std::string::npos) << what;
    }
    EXPECT_THROW(maps::open_tiled_map(tif.string()), maps::MapError) << bad;
  }
  const fs::path store_path = temp_dir() / "bad_stated.mbtiles";
  fs::remove(store_path);
  {
    maps::MbtilesStore store(store_path.string(), maps::MbtilesStore::Mode::kReadWrite);
    set_gdal_item(tif, "3");
    maps::import_raster(tif.string(), store);
    EXPECT_THROW(maps::set_stated_accuracy(store, 0.0), maps::MapError);
    EXPECT_THROW(maps::set_stated_accuracy(store, std::nan("")), maps::MapError);
    store.set_metadata(maps::kAccuracyMetadataKey, "-1");  // as a hand edit would
  }
  EXPECT_THROW(maps::open_tiled_map(store_path.string()), maps::MapError);
}
