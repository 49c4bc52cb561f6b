// Internal to orthonav_maps: opening GDAL rasters and converting between WGS84 and a raster's own
// CRS, shared by the imagery (GeoRaster) and the terrain (Dem) readers. Errors are MapError with
// the path and what to fix.
#pragma once

#include <gdal_priv.h>
#include <ogr_spatialref.h>

#include <array>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "geo/geo.hpp"
#include "maps/map_source.hpp"

namespace orthonav::maps::detail {

// OGR transformations are not thread-safe: one mutex guards both directions.
struct CrsTransforms {
  OGRSpatialReference wgs84;
  OGRSpatialReference crs;
  std::unique_ptr<OGRCoordinateTransformation> to_crs;
  std::unique_ptr<OGRCoordinateTransformation> to_wgs84;
  std::mutex mutex;
};

struct DatasetCloser {
  void operator()(GDALDataset* d) const { GDALClose(d); }
};
using DatasetPtr = std::unique_ptr<GDALDataset, DatasetCloser>;

// `what` names the file's role in messages ("map", "DEM").
DatasetPtr open_dataset(const std::string& path, const std::string& what);
// The raster's kAccuracyGdalItem, when it has one (MapError when it is not a plausible CE90).
std::optional<double> stated_accuracy_of(GDALDataset& ds, const std::string& path);
std::array<double, 6> geotransform_of(GDALDataset& ds, const std::string& path, const std::string& what);
// crs_if_missing: e.g. "EPSG:2056" for a world file without .prj; empty = the file must carry one.
std::shared_ptr<CrsTransforms> transforms_of(GDALDataset& ds, const std::string& path, const std::string& what,
                                             const std::string& crs_if_missing);

// Pixel-space (GDAL convention) point of a raster to lat/lon.
geo::LatLon pixel_to_latlon(const std::array<double, 6>& gt, CrsTransforms& t, double col, double row);
// Lat/lon extent of a width x height raster, sampled along its edges (projected grids are not
// lat/lon rectangles).
GeoBounds raster_bounds(const std::array<double, 6>& gt, CrsTransforms& t, int width, int height);

}  // namespace orthonav::maps::detail
