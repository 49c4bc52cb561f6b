#include "sim/geotiff.hpp"

#include <gdal_priv.h>
#include <ogr_spatialref.h>

#include <memory>
#include <vector>

#include "sim/sim_error.hpp"

namespace orthonav::sim {

void write_geotiff(const std::filesystem::path& file, const cv::Mat& bgr, const std::array<double, 6>& geotransform,
                   const std::string& crs, const cv::Mat& valid) {
  if (bgr.empty() || bgr.type() != CV_8UC3) throw SimError("write_geotiff: image must be CV_8UC3 BGR");
  if (!valid.empty() && (valid.size() != bgr.size() || valid.type() != CV_8UC1)) {
    throw SimError("write_geotiff: valid mask must be CV_8UC1 of the image size");
  }
  GDALAllRegister();
  GDALDriver* driver = GetGDALDriverManager()->GetDriverByName("GTiff");
  if (!driver) throw SimError("write_geotiff: GDAL has no GTiff driver");
  OGRSpatialReference srs;
  if (srs.SetFromUserInput(crs.c_str()) != OGRERR_NONE) throw SimError("write_geotiff: cannot understand CRS '" + crs + "'");
  char* wkt = nullptr;
  srs.exportToWkt(&wkt);
  const std::string wkt_str = wkt ? wkt : "";
  CPLFree(wkt);

  const char* options[] = {"TILED=YES", "COMPRESS=DEFLATE", nullptr};
  std::unique_ptr<GDALDataset, void (*)(GDALDataset*)> ds(
      driver->Create(file.string().c_str(), bgr.cols, bgr.rows, 3, GDT_Byte, const_cast<char**>(options)),
      [](GDALDataset* d) { GDALClose(d); });
  if (!ds) throw SimError("write_geotiff: cannot create " + file.string() + " (" + CPLGetLastErrorMsg() + ")");
  std::array<double, 6> gt = geotransform;
  ds->SetGeoTransform(gt.data());
  ds->SetProjection(wkt_str.c_str());
  std::vector<cv::Mat> planes;
  cv::split(bgr, planes);
  for (int b = 0; b < 3; ++b) {
    cv::Mat plane = planes[2 - b].clone();  // band 1 = red
    if (ds->GetRasterBand(b + 1)->RasterIO(GF_Write, 0, 0, bgr.cols, bgr.rows, plane.data, bgr.cols, bgr.rows, GDT_Byte,
                                           0, 0) != CE_None) {
      throw SimError("write_geotiff: writing " + file.string() + " failed (" + CPLGetLastErrorMsg() + ")");
    }
  }
  if (!valid.empty()) {
    if (ds->CreateMaskBand(GMF_PER_DATASET) != CE_None) throw SimError("write_geotiff: cannot add a mask band");
    cv::Mat mask = valid.clone();
    if (ds->GetRasterBand(1)->GetMaskBand()->RasterIO(GF_Write, 0, 0, bgr.cols, bgr.rows, mask.data, bgr.cols, bgr.rows,
                                                      GDT_Byte, 0, 0) != CE_None) {
      throw SimError("write_geotiff: writing the mask of " + file.string() + " failed");
    }
  }
}

}  // namespace orthonav::sim
