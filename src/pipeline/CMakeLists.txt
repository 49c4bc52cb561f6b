add_library(orthonav_pipeline nav_pipeline.cpp navigator.cpp)
target_include_directories(orthonav_pipeline PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_pipeline PUBLIC orthonav_estimation orthonav_vision orthonav_maps
  PRIVATE orthonav_warnings)
