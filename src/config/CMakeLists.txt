add_library(orthonav_config config_file.cpp)
target_include_directories(orthonav_config PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_config PUBLIC CLI11::CLI11 PRIVATE yaml-cpp orthonav_warnings)
