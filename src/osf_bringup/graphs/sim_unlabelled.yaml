# The simulated rig with perception from what real cameras give: camera_ingest masks each view
# by background subtraction against the bridge's latched empty-table captures (blobs named
# object_k, shadows and the pusher left out), and the estimator matches the configured objects
# to the blobs itself (osf_perception/estimation/identify.py). Otherwise as sim_perception.yaml.
# run_graph share/osf_bringup/graphs/sim_unlabelled.yaml
nodes:
  bridge:
    package: osf_sim_bridge
    executable: pybullet_bridge
    params_files: [package://osf_sim_bridge/config/pybullet_bridge.yaml]
  camera_ingest:
    package: osf_perception
    executable: camera_ingest
    params_files: [package://osf_perception/config/camera_ingest.yaml]
    parameters: {calibration_file: "package://osf_sim_bridge/calib/sim_default.yaml",
                 mask_source: background}
  estimator:
    package: osf_perception
    executable: estimator
    params_files: [package://osf_perception/config/estimator.yaml]
    respawn: true
  planner:
    package: osf_planner
    executable: planner
    params_files: [package://osf_planner/config/planner.yaml]
