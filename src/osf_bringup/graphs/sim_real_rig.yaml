# real_rig.yaml rehearsed on the simulator: the same nodes and parameters, but the world. The
# bridge plays the three cameras (raw frames on /cameras/<cam>/image_raw and latched
# empty-table captures; no masks, names or ground truth to any node) and the ViperX 300's
# ros2_control behind viperx_driver, in continuous timing with the arm in the cameras' view; at
# start it renders the board pictures the calibrator calibrates from. /sim/ground_truth is for
# scoring only. The parameters that bind the world (the cameras' source, the folders) are the
# only ones that differ from real_rig.yaml (tests/test_graph_files.py).
# run_graph share/osf_bringup/graphs/sim_real_rig.yaml   (writes sim_rig/ in the working folder)
nodes:
  bridge:
    package: osf_sim_bridge
    executable: pybullet_bridge
    params_files: [package://osf_sim_bridge/config/pybullet_bridge.yaml]
    parameters:
      pusher: vx300s
      mode: continuous
      masks: false
      calibration_shoot: sim_rig/board
      # Webcams in a room (osf_sim_bridge.webcam), at levels chosen, not measured here, for
      # 640x480 UVC webcams indoors: 2 levels of pixel noise; exposure and white balance
      # hunting by 3 % and 2 % over about 20 s; one frame in 50 lost; 100 ms from exposure to
      # the application (two to three frame periods at 30 fps) with 20 ms of jitter. The
      # light is the bridge's, which the estimator searches for (light.model real) untold.
      webcam_noise_std: 2.0
      webcam_exposure_drift: 0.03
      webcam_white_balance_drift: 0.02
      webcam_drop_rate: 0.02
      webcam_latency: 0.1
      webcam_latency_jitter: 0.02
  calibrator:
    package: osf_perception
    executable: calibrator
    params_files: [package://osf_perception/config/calibrator.yaml]
    parameters: {calibrate_on_start: true, image_folder: sim_rig/board,
                 output_file: sim_rig/rig.yaml}
  camera_ingest:
    package: osf_perception
    executable: camera_ingest
    params_files: [package://osf_perception/config/camera_ingest.yaml]
    parameters:
      source: topics                           # the bridge's /cameras/<cam>/image_raw
      mask_source: background
      background_dir: ""                       # the bridge's latched empty-table captures
  estimator:
    package: osf_perception
    executable: estimator
    params_files: [package://osf_perception/config/estimator.yaml]
    parameters: {preset: full, background_topic: true, light.model: real}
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
