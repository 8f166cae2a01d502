# Parameters of the calibrator node. Images: one <camera>.png per rig camera, taken with the
# board on the table at board.table_from_board, plus any extra views for COLMAP.
/calibrator:
  ros__parameters:
    cameras: ["cam0", "cam1", "cam2"]
    intrinsics_file: ""       # "" = COLMAP's estimate (sfm route); else keep this file's
    output_file: calib/rig.yaml
    image_folder: ""          # default folder when a request names none
    calibrate_on_start: false # calibrate from image_folder once its pictures are newer than
    start_timeout: 120.0      # output_file (waiting this many s at most)
    route: sfm                # sfm (COLMAP + PnP, the paper's) or pnp (board only)
    threads: 2
    seed: 0
    board.squares_x: 7
    board.squares_y: 5
    board.square: 0.04        # metres, as printed
    board.marker: 0.03
    board.dictionary: DICT_5X5_100
    # top-left corner, face up at the table centre, on a 0.5 mm sheet
    board.table_from_board: [-0.14, 0.10, 0.0005, 1.0, 0.0, 0.0, 0.0]
