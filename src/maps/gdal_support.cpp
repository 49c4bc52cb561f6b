#include "maps/gdal_support.hpp"

#include "maps/map_source.hpp"

#include <algorithm>
#include <cmath>

namespace orthonav::maps::detail {

namespace {
void ensure_gdal_registered() {
  static std::once_flag once;
  std::call_once(once, [] {
    GDALAllRegister();
    CPLSetErrorHandler(CPLQuietErrorHandler);  // errors are reported through MapError instead
  });
}
}  // namespace

DatasetPtr open_dataset(const std::string& path, const std::string& what) {
  ensure_gdal_registered();
  DatasetPtr ds(static_cast<GDALDataset*>(GDALOpen(path.c_str(), GA_ReadOnly)));
  if (!ds) {
    throw MapError(what + " '" + path + "': GDAL cannot open it (" + CPLGetLastErrorMsg() +
                   "); give a GeoTIFF, a VRT or an image with a world file");
  }
  if (ds->GetRasterCount() < 1) throw MapError(what + " '" + path + "': the file has no raster bands");
  return ds;
}

std::array<double, 6> geotransform_of(GDALDataset& ds, const std::string& path, const std::string& what) {
  std::array<double, 6> gt{};
  if (ds.GetGeoTransform(gt.data()) != CE_None)
    throw MapError(what + " '" + path + "': no georeference (no GeoTIFF tags and no world file beside it)");
  return gt;
}

std::shared_ptr<CrsTransforms> transforms_of(GDALDataset& ds, const std::string& path, const std::string& what,
                                             const std::string& crs_if_missing) {
  auto t = std::make_shared<CrsTransforms>();
  t->wgs84.SetWellKnownGeogCS("WGS84");
  t->wgs84.SetAxisMappingStrategy(OAMS_TRADITIONAL_GIS_ORDER);
  const OGRSpatialReference* srs = ds.GetSpatialRef();
  if (srs && !srs->IsEmpty()) {
    t->crs = *srs;
  } else if (!crs_if_missing.empty()) {
    if (t->crs.SetFromUserInput(crs_if_missing.c_str()) != OGRERR_NONE)
      throw MapError(what + " '" + path + "': cannot understand CRS '" + crs_if_missing + "'");
  } else {
    throw MapError(what + " '" + path +
                   "': the file has no coordinate reference system; add a .prj beside it or pass the CRS (e.g. EPSG:2056)");
  }
  t->crs.SetAxisMappingStrategy(OAMS_TRADITIONAL_GIS_ORDER);
  t->to_crs.reset(OGRCreateCoordinateTransformation(&t->wgs84, &t->crs));
  t->to_wgs84.reset(OGRCreateCoordinateTransformation(&t->crs, &t->wgs84));
  if (!t->to_crs || !t->to_wgs84)
    throw MapError(what + " '" + path + "': no transformation between its CRS and WGS84");
  return t;
}

geo::LatLon pixel_to_latlon(const std::array<double, 6>& gt, CrsTransforms& t, double col, double row) {
  double x = gt[0] + col * gt[1] + row * gt[2];
  double y = gt[3] + col * gt[4] + row * gt[5];
  std::lock_guard lock(t.mutex);
  if (!t.to_wgs84->Transform(1, &x, &y)) return {std::nan(""), std::nan("")};
  return {y, x};
}

GeoBounds raster_bounds(const std::array<double, 6>& gt, CrsTransforms& t, int width, int height) {
  GeoBounds b{90, -90, 180, -180};
  constexpr int kSteps = 16;
  for (int i = 0; i <= kSteps; ++i)
    for (int j = 0; j <= kSteps; ++j) {
      if (i != 0 && i != kSteps && j != 0 && j != kSteps) continue;
      const geo::LatLon p = pixel_to_latlon(gt, t, width * i / double(kSteps), height * j / double(kSteps));
      if (!geo::is_valid(p)) continue;
      b.min_lat_deg = std::min(b.min_lat_deg, p.lat_deg), b.max_lat_deg = std::max(b.max_lat_deg, p.lat_deg);
      b.min_lon_deg = std::min(b.min_lon_deg, p.lon_deg), b.max_lon_deg = std::max(b.max_lon_deg, p.lon_deg);
    }
  return b;
}

std::optional<double> stated_accuracy_of(GDALDataset& ds, const std::string& path) {
  const char* item = ds.GetMetadataItem(kAccuracyGdalItem);
  if (!item) return std::nullopt;
  return parse_accuracy_ce90_m(item, "map '" + path + "' (metadata " + kAccuracyGdalItem + ")");
}

}  // namespace orthonav::maps::detail
