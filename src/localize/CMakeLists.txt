# Object localization (S6): pixel -> ground point with its covariance. Pure geometry.
add_library(orthonav_localize object_localizer.cpp)
target_include_directories(orthonav_localize PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_localize PUBLIC orthonav_geo ${OpenCV_LIBS} PRIVATE orthonav_warnings)
