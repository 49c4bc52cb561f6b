// Writes an 8-bit BGR image as a georeferenced GeoTIFF with a nodata mask: to export a seasonal
// variant of a map as a second epoch, and for tests that need small synthetic maps.
#pragma once

#include <array>
#include <filesystem>
#include <string>

#include <opencv2/core.hpp>

namespace orthonav::sim {

// `geotransform` in GDAL's convention (top-left corner of the top-left pixel, pixel size; row
// rotation terms usually 0); `crs` anything GDAL understands ("EPSG:32632", WKT). `valid`
// (CV_8UC1, optional) becomes the mask band (0 = no imagery). Throws SimError.
void write_geotiff(const std::filesystem::path& file, const cv::Mat& bgr, const std::array<double, 6>& geotransform,
                   const std::string& crs, const cv::Mat& valid = cv::Mat());

}  // namespace orthonav::sim
