# Vision: visual odometry, satellite matching (CPU structure backend, naive baseline, ONNX backend),
# keyframe policy, asynchronous match worker and re-localization search.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc calib3d features2d video dnn)
find_package(Threads REQUIRED)
add_library(orthonav_vision camera_geometry.cpp structure.cpp cpu_matcher.cpp naive_matcher.cpp
  learned_matcher.cpp synthetic_view.cpp visual_odometry.cpp keyframe_policy.cpp match_worker.cpp
  relocalization.cpp match_budget.cpp)
target_include_directories(orthonav_vision PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(orthonav_vision PUBLIC orthonav_maps orthonav_geo ${OpenCV_LIBS}
  Threads::Threads PRIVATE orthonav_warnings)

# Optional TensorRT component: only detected and flagged here; see docs/learned_matcher.md.
option(ORTHONAV_WITH_TENSORRT "Look for TensorRT (Jetson) for the learned matcher" ON)
if(ORTHONAV_WITH_TENSORRT)
  find_path(TENSORRT_INCLUDE_DIR NvInfer.h PATH_SUFFIXES include)
  find_library(TENSORRT_NVINFER nvinfer)
  if(TENSORRT_INCLUDE_DIR AND TENSORRT_NVINFER)
    message(STATUS "orthonav_vision: TensorRT found (${TENSORRT_NVINFER})")
    target_compile_definitions(orthonav_vision PRIVATE ORTHONAV_HAVE_TENSORRT=1)
  else()
    message(STATUS "orthonav_vision: TensorRT not found; learned matcher uses OpenCV DNN only")
  endif()
endif()
