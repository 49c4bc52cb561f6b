# `orthonav run` wiring: the flight-controller link, the estimator and the GPS_INPUT policy.
add_library(orthonav_service nav_policy.cpp service.cpp)
target_include_directories(orthonav_service PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_link_libraries(orthonav_service PUBLIC orthonav_fc orthonav_estimation orthonav_geo
  PRIVATE spdlog::spdlog orthonav_warnings)
