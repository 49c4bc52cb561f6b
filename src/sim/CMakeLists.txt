# The flight simulator: trajectory, IMU/telemetry, camera + renderer, sensor chain, seasonal
# appearance change, routes, and simulate() writing a replay dataset.
add_library(orthonav_sim
  trajectory.cpp imu.cpp camera.cpp terrain.cpp unknown_sensors.cpp renderer.cpp sensor.cpp appearance.cpp geometric_change.cpp route.cpp geotiff.cpp simulator.cpp)
target_include_directories(orthonav_sim PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_sim PUBLIC orthonav_dataset orthonav_maps orthonav_geo ${OpenCV_LIBS}
  PRIVATE GDAL::GDAL orthonav_warnings)
