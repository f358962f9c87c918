# The camera the data engine renders its BEVs with (the networks' training camera), as a pacer
# camera file: ROS camera_calibration's YAML (CameraInfo) plus camera_pose. See docs/CAMERA.md.
# 960 x 720, 90 deg horizontal field of view, square pixels, no distortion, 0.75 m above the
# ground, pitched 30 deg down, looking straight ahead.
image_width: 960
image_height: 720
camera_name: pacer_training_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [480.0, 0.0, 479.5, 0.0, 480.0, 359.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [480.0, 0.0, 479.5, 0.0, 0.0, 480.0, 359.5, 0.0, 0.0, 0.0, 1.0, 0.0]
# Pose of the camera in base_link (REP 103: x forward, y left, z up; base_link's origin on the
# ground). Orientation of the camera body frame (x along the optical axis, y left, z up) as
# roll, pitch, yaw in degrees: pitch > 0 looks down.
camera_pose:
  parent_frame: base_link
  height: 0.75
  rpy_deg: [0.0, 30.0, 0.0]
