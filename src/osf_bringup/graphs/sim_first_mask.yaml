# The appendix's masks in the first frame only: camera_ingest sends the bridge's masks with the
# first observation and none after; the estimator makes its initial estimate from them (the
# appendix's 1000 x 20 at sigma 0.2, IoU), then tracks by appearance alone (500 x 2 at sigma
# 0.01, MSE, candidates rendered at 32 px) over the bridge's latched empty-table captures,
# under the light it estimated. Otherwise as sim_perception.yaml.
# run_graph share/osf_bringup/graphs/sim_first_mask.yaml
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
                 mask_frames: first}
  estimator:
    package: osf_perception
    executable: estimator
    params_files: [package://osf_perception/config/estimator.yaml]
    parameters: {background_topic: true, initial.population: 1000, initial.iterations: 20,
                 tracking.loss: mse, tracking.population: 500, tracking.image_size: 32,
                 tracking.separable: false,  # per-object losses need masks in every frame
                 tracking.rest_prior: 0.0}   # free: the prior is unmeasured with appearance
    respawn: true
  planner:
    package: osf_planner
    executable: planner
    params_files: [package://osf_planner/config/planner.yaml]
