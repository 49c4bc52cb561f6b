%YAML:1.0
# A 1280 x 720 nadir camera with a 60 degree horizontal field of view and mild barrel distortion, in
# the layout OpenCV's calibration tools write (plus orthonav's keys). Used by bench_live and as an
# example for integrators: replace the intrinsics with your calibration.
image_width: 1280
image_height: 720
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1108.5125168440816, 0., 639.5, 0., 1108.5125168440816, 359.5, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.05, 0.01, 0.0004, -0.0003, 0. ]
camera_to_body_rpy_deg: [ 0., 0., 0. ]
latency_s: 0.03
time_offset_s: 0.
rate_hz: 3.
