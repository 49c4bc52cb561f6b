add_library(orthonav_estimation strapdown.cpp dead_reckoning.cpp
  eskf_state.cpp eskf_propagation.cpp eskf_measurements.cpp chi_square.cpp aid_source.cpp
  eskf_update.cpp eskf_output.cpp output_predictor.cpp eskf.cpp eskf_intake.cpp eskf_fusion.cpp
  eskf_control.cpp eskf_estimator.cpp)
target_include_directories(orthonav_estimation PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_estimation PUBLIC orthonav_geo PRIVATE orthonav_warnings)
