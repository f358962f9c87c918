# The camera of the node's camera-frame benchmark (bench.py --camera-info 640,640,639.5,359.5,
# -0.05,0.01): 1280 x 720, 90 deg horizontal field of view, light barrel distortion, at the
# training camera's 0.75 m and 30 deg down.
image_width: 1280
image_height: 720
camera_name: bench_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [640.0, 0.0, 639.5, 0.0, 640.0, 359.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.05, 0.01, 0.0, 0.0, 0.0]
camera_pose:
  parent_frame: base_link
  height: 0.75
  rpy_deg: [0.0, 30.0, 0.0]
