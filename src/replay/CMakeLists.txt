add_library(orthonav_replay replay.cpp vo_check.cpp)
target_include_directories(orthonav_replay PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_replay PUBLIC orthonav_dataset orthonav_estimation orthonav_score orthonav_maps orthonav_pipeline
  PRIVATE spdlog::spdlog orthonav_warnings)
