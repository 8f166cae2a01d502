# The simulated rig with perception in the loop: the bridge's cameras at their native 640x480,
# camera_ingest bundling them with the bridge's labelled masks, the estimator's scene for the
# planner. The ground truth (/sim/ground_truth) is only for scoring.
# run_graph share/osf_bringup/graphs/sim_perception.yaml
nodes:
  bridge:
    package: osf_sim_bridge
    executable: pybullet_bridge
    params_files: [package://osf_sim_bridge/config/pybullet_bridge.yaml]
  camera_ingest:
    package: osf_perception
    executable: camera_ingest
    params_files: [package://osf_perception/config/camera_ingest.yaml]
    parameters: {calibration_file: "package://osf_sim_bridge/calib/sim_default.yaml"}
  estimator:
    package: osf_perception
    executable: estimator
    params_files: [package://osf_perception/config/estimator.yaml]
    respawn: true
  planner:
    package: osf_planner
    executable: planner
    params_files: [package://osf_planner/config/planner.yaml]
