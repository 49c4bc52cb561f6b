# `orthonav run`: wires the flight-controller link and the camera to the NavPipeline, the GPS_INPUT
# mapping from the filter's output predictor, and the run recorder.
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
add_library(orthonav_service gps_mapping.cpp service.cpp recorder.cpp lifecycle.cpp state_file.cpp systemd_notify.cpp thermal.cpp doctor.cpp)
target_include_directories(orthonav_service PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_link_libraries(orthonav_service PUBLIC orthonav_fc orthonav_pipeline orthonav_camera orthonav_estimation orthonav_geo
  PRIVATE orthonav_api orthonav_localize orthonav_maps spdlog::spdlog PkgConfig::SYSTEMD orthonav_warnings)
