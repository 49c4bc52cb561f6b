add_library(orthonav_dataset dataset.cpp records.cpp flight_yaml.cpp geotagged.cpp exif.cpp csv.cpp)
target_include_directories(orthonav_dataset PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_dataset PUBLIC orthonav_geo ${OpenCV_LIBS} PRIVATE yaml-cpp PkgConfig::EXIF orthonav_warnings)
