add_library(orthonav_geo local_frame.cpp web_mercator.cpp attitude.cpp camera_model.cpp)
target_include_directories(orthonav_geo PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_geo PUBLIC Eigen3::Eigen PRIVATE PkgConfig::GEOGRAPHICLIB orthonav_warnings)
