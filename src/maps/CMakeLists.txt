find_package(SQLite3 REQUIRED)
add_library(orthonav_maps map_source.cpp geo_raster.cpp map_window.cpp gdal_support.cpp dem.cpp tiled_map.cpp gdal_tiles.cpp mbtiles.cpp
  flight_plan.cpp tile_check.cpp tile_import.cpp)
target_include_directories(orthonav_maps PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_maps PUBLIC orthonav_geo ${OpenCV_LIBS} PRIVATE GDAL::GDAL SQLite::SQLite3 nlohmann_json::nlohmann_json spdlog::spdlog orthonav_warnings)
