# Parameters of the pybullet_bridge node (descriptions: the node's declared parameters).
/pybullet_bridge:
  ros__parameters:
    cameras_file: ""          # "" = share/osf_sim_bridge/calib/sim_default.yaml
    objects: ["003_cracker_box", "006_mustard_bottle", "010_potted_meat_can"]
    seed: 0
    mode: lockstep            # or continuous
    max_speed: 0.5            # m/s
    command_timeout: 0.5      # s, continuous mode
    control_rate: 60.0        # Hz, continuous mode
    publish_rate: 5.0         # Hz, continuous mode
    render_width: 0           # 0 = native calibration size
    render_height: 0
    settle_steps: 1000
    ycb_root: ""
    light_direction: [0.3, -0.4, 0.85]
    shadow: true
    pusher: cylinder          # or vx300s: the simulated ViperX 300 (continuous mode, with viperx_driver)
    mount_file: ""            # "" = share/osf_viperx/calib/vx300s_mount.yaml
    robot_name: vx300s
    tool_offset: [0.23, 0.0, 0.0]   # m, as viperx_driver's: the pusher tip in the end-effector frame
    arm_ready_xy: [0.0, 0.15]
    republish_period: 2.0     # lockstep: s without a command before the state is re-published (same stamp); 0 = never
    webcam_noise_std: 0.0     # webcams (osf_sim_bridge.webcam), all off: the renders as they are
    webcam_exposure_drift: 0.0
    webcam_white_balance_drift: 0.0
    webcam_drop_rate: 0.0
    webcam_latency: 0.0       # s, continuous mode
    webcam_latency_jitter: 0.0
