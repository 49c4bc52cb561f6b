add_library(orthonav_score score.cpp report.cpp track_plot.cpp error_plot.cpp plot_style.cpp trajectory_alignment.cpp)
target_include_directories(orthonav_score PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_score PUBLIC orthonav_dataset orthonav_maps PRIVATE nlohmann_json::nlohmann_json orthonav_warnings)
