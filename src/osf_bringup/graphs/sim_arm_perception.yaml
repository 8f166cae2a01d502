# The simulated ViperX 300 as the pusher, with perception: the bridge plays the arm's
# ros2_control (continuous timing), viperx_driver turns the planner's velocities into joint
# trajectories, as on the real rig.
# run_graph share/osf_bringup/graphs/sim_arm_perception.yaml
nodes:
  bridge:
    package: osf_sim_bridge
    executable: pybullet_bridge
    params_files: [package://osf_sim_bridge/config/pybullet_bridge.yaml]
    parameters: {pusher: vx300s, mode: continuous}
  viperx_driver:
    package: osf_viperx
    executable: viperx_driver
    params_files: [package://osf_viperx/config/viperx_driver.yaml]
    parameters: {mode: continuous}
  camera_ingest:
    package: osf_perception
    executable: camera_ingest
    params_files: [package://osf_perception/config/camera_ingest.yaml]
    parameters: {calibration_file: "package://osf_sim_bridge/calib/sim_default.yaml"}
  estimator:
    package: osf_perception
    executable: estimator
    params_files: [package://osf_perception/config/estimator.yaml]
    parameters: {torch_threads: 1}   # the continuous bridge's renders keep a core busy
    respawn: true
  planner:
    package: osf_planner
    executable: planner
    params_files: [package://osf_planner/config/planner.yaml]
    # Streaming keeps up only if a plan is quick: one update of 400 samples (800 x 2 planned
    # 6-13 s a plan with the arm's graph on two cores; benchmarks/closed_loop.py, sim_arm).
    parameters: {timing: continuous, samples: 400, iterations: 1}
