# ROS camera_info (camera_calibration_parsers) form of wide_lens.yaml: a 640x480 camera with a
# 600 px focal length (the paper's scenarios' intrinsics) behind a wide-angle lens with
# strong barrel distortion (k1 = -0.28: a corner pixel moves by ~50 px).
image_width: 640
image_height: 480
camera_name: vsasfm_wide_lens
camera_matrix:
  rows: 3
  cols: 3
  data: [600.0, 0.0, 319.5, 0.0, 600.0, 239.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.28, 0.09, 0.0008, -0.0005, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [600.0, 0.0, 319.5, 0.0, 0.0, 600.0, 239.5, 0.0, 0.0, 0.0, 1.0, 0.0]
