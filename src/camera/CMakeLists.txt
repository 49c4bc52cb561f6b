# Camera input for the live service: the camera configuration (YAML, OpenCV calibration layout),
# frame sources (V4L2 / GStreamer through OpenCV videoio, a replay dataset played in real time, a
# nadir view rendered from a simulator's true pose) and the bounded capture queue/thread.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs videoio)
add_library(orthonav_camera camera_config.cpp frame_source.cpp video_source.cpp dataset_source.cpp render_source.cpp
  capture.cpp camera_check.cpp)
target_include_directories(orthonav_camera PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_camera PUBLIC orthonav_dataset orthonav_geo ${OpenCV_LIBS}
  PRIVATE orthonav_sim orthonav_maps spdlog::spdlog orthonav_warnings)
