# The flight-controller edge: heartbeat, autopilot tracking, stream requests, sensor ingest,
# the GPS_INPUT timer, telemetry and commands, over the self-reconnecting link.
add_library(orthonav_fc gps_time.cpp gps_input.cpp commands.cpp statustext.cpp autopilot_tracker.cpp
  stream_requests.cpp boot_clock.cpp ingest.cpp fc_link.cpp)
target_include_directories(orthonav_fc PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
target_link_libraries(orthonav_fc PUBLIC orthonav_mavlink orthonav_link PRIVATE spdlog::spdlog orthonav_warnings)
