add_library(orthonav_maps geo_raster.cpp map_window.cpp gdal_support.cpp dem.cpp)
target_include_directories(orthonav_maps PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_maps PUBLIC orthonav_geo ${OpenCV_LIBS} PRIVATE GDAL::GDAL orthonav_warnings)
