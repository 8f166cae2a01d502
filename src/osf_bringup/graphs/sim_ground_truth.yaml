# The simulated rig on ground truth: the bridge's /sim/ground_truth is the planner's scene.
# run_graph share/osf_bringup/graphs/sim_ground_truth.yaml
nodes:
  bridge:
    package: osf_sim_bridge
    executable: pybullet_bridge
    params_files: [package://osf_sim_bridge/config/pybullet_bridge.yaml]
    parameters: {render_width: 64, render_height: 48}    # nobody looks: render small
    remaps: {/sim/ground_truth: /osf/scene}
  planner:
    package: osf_planner
    executable: planner
    params_files: [package://osf_planner/config/planner.yaml]
