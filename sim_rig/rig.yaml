# Written by the osf-push calibrator from sim_rig/board, route sfm.
# cam0: pose from sfm+pnp, board reprojection 2.02 px
# cam1: pose from sfm+pnp, board reprojection 1.07 px
# cam2: pose from sfm+pnp, board reprojection 2.10 px
format_version: 1
frame_id: table
cameras:
- camera_name: cam0
  image_width: 640
  image_height: 480
  camera_matrix:
    rows: 3
    cols: 3
    data: [619.8019237096728, 0.0, 320.0, 0.0, 619.1655794560544, 240.0, 0.0, 0.0,
      1.0]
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
    data: [619.8019237096728, 0.0, 320.0, 0.0, 0.0, 619.1655794560544, 240.0, 0.0,
      0.0, 0.0, 1.0, 0.0]
  table_from_camera:
    position: [-0.5351209791673046, -0.3106711879842664, 0.48114703041064344]
    orientation: [0.7713793380693273, -0.445792237362898, 0.22705070537026187, -0.39330799012678924]
  reprojection_error_px: 2.0182934514471698
- camera_name: cam1
  image_width: 640
  image_height: 480
  camera_matrix:
    rows: 3
    cols: 3
    data: [619.8019237096728, 0.0, 320.0, 0.0, 619.1655794560544, 240.0, 0.0, 0.0,
      1.0]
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
    data: [619.8019237096728, 0.0, 320.0, 0.0, 0.0, 619.1655794560544, 240.0, 0.0,
      0.0, 0.0, 1.0, 0.0]
  table_from_camera:
    position: [-0.00013684792904205406, -0.6200286031147177, 0.48087921501100545]
    orientation: [0.8908670986500354, -0.0001617312036258922, 0.0003174284976822927,
      -0.4542638942564493]
  reprojection_error_px: 1.0737763363841453
- camera_name: cam2
  image_width: 640
  image_height: 480
  camera_matrix:
    rows: 3
    cols: 3
    data: [619.8019237096728, 0.0, 320.0, 0.0, 619.1655794560544, 240.0, 0.0, 0.0,
      1.0]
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
    data: [619.8019237096728, 0.0, 320.0, 0.0, 0.0, 619.1655794560544, 240.0, 0.0,
      0.0, 0.0, 1.0, 0.0]
  table_from_camera:
    position: [0.5352320580838569, -0.3111986207646254, 0.4816544158373267]
    orientation: [0.7718073357263153, 0.44546031192236024, -0.22653100403298043, -0.3931440591346767]
  reprojection_error_px: 2.0979920342583824
