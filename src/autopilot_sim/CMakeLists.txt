# `orthonav autopilot-sim`: the simulator's fixed-wing flown in real time behind a MAVLink link that
# behaves like ArduPlane towards a companion computer, for closed-loop tests of `orthonav run`.
add_library(orthonav_autopilot_sim autopilot_sim.cpp sim_score.cpp)
target_include_directories(orthonav_autopilot_sim PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_autopilot_sim PUBLIC orthonav_sim orthonav_link orthonav_mavlink orthonav_geo
  nlohmann_json::nlohmann_json PRIVATE orthonav_maps orthonav_dataset spdlog::spdlog orthonav_warnings)
