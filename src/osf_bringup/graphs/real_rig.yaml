# The real rig: three USB cameras through OpenCV, masks by background subtraction against
# empty-table captures, the calibrator (COLMAP + PnP) calibrating at start from board pictures
# taken since the last calibration (calib/board/<camera>.png, plus hand-held views), the
# estimator, the planner in continuous timing and the ViperX 300 driver. Set the devices, the
# folders and the models for your rig (or override: run_graph real_rig.yaml
# camera_ingest.background_dir:=...). The estimator searches the light as the appendix's 7-D
# spotlight (light.model: real); a detector publishing SceneState poses on /osf/prior starts
# its estimate from them. sim_real_rig.yaml rehearses this graph on the simulator: the two
# differ only in the world (tests/test_graph_files.py).
nodes:
  calibrator:
    package: osf_perception
    executable: calibrator
    params_files: [package://osf_perception/config/calibrator.yaml]
    parameters: {calibrate_on_start: true, image_folder: calib/board}
  camera_ingest:
    package: osf_perception
    executable: camera_ingest
    params_files: [package://osf_perception/config/camera_ingest.yaml]
    parameters:
      source: opencv
      opencv_sources: ["0", "2", "4"]          # /dev/video0, 2, 4
      mask_source: background
      background_dir: calib/backgrounds        # <camera>.png captures of the empty table
  estimator:
    package: osf_perception
    executable: estimator
    params_files: [package://osf_perception/config/estimator.yaml]
    parameters: {preset: full, background_dir: calib/backgrounds, light.model: real}
    respawn: true
  planner:
    package: osf_planner
    executable: planner
    params_files: [package://osf_planner/config/planner.yaml]
    # Streaming keeps up only if a plan is quick: one update of 400 samples (800 x 2 planned
    # 6-13 s a plan with the arm's graph on two cores; benchmarks/closed_loop.py, sim_arm).
    parameters: {timing: continuous, samples: 400, iterations: 1}
  viperx_driver:
    package: osf_viperx
    executable: viperx_driver
    params_files: [package://osf_viperx/config/viperx_driver.yaml]
    parameters: {mode: continuous}
