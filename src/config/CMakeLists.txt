add_library(orthonav_config config_file.cpp sensor_file.cpp)
target_include_directories(orthonav_config PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_config PUBLIC CLI11::CLI11 orthonav_estimation PRIVATE yaml-cpp orthonav_warnings)
