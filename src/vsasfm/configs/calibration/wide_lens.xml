<?xml version="1.0"?>
<opencv_storage>
<calibration_time>"synthetic (vsasfm example)"</calibration_time>
<image_width>640</image_width>
<image_height>480</image_height>
<camera_matrix type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    600. 0. 319.5 0. 600. 239.5 0. 0. 1.</data></camera_matrix>
<distortion_coefficients type_id="opencv-matrix">
  <rows>1</rows>
  <cols>5</cols>
  <dt>d</dt>
  <data>
    -0.28000000000000003 0.089999999999999997 0.00080000000000000004
    -0.00050000000000000001 0.</data></distortion_coefficients>
</opencv_storage>
