add_library(orthonav_estimation strapdown.cpp dead_reckoning.cpp)
target_include_directories(orthonav_estimation PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_estimation PUBLIC orthonav_geo ${OpenCV_LIBS} PRIVATE orthonav_warnings)
