add_executable(orthonav main.cpp commands.cpp cmd_match.cpp cmd_link.cpp cmd_autopilot_sim.cpp cmd_maps.cpp)
target_link_libraries(orthonav PRIVATE orthonav_autopilot_sim orthonav_camera orthonav_service orthonav_fc orthonav_link orthonav_mavlink orthonav_vision nlohmann_json::nlohmann_json orthonav_replay orthonav_sim orthonav_score orthonav_dataset
  orthonav_estimation orthonav_tilefetch orthonav_config orthonav_maps orthonav_geo CLI11::CLI11 spdlog::spdlog orthonav_warnings)
target_compile_definitions(orthonav PRIVATE ORTHONAV_DATA_DIR="${PROJECT_SOURCE_DIR}/data"
  ORTHONAV_VERSION="${PROJECT_VERSION}")
