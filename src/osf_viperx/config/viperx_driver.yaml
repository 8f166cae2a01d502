# Parameters of the viperx_driver node (descriptions: the node's declared parameters).
/viperx_driver:
  ros__parameters:
    robot_name: vx300s        # /vx300s/arm_controller/joint_trajectory, /vx300s/joint_states
    mount_file: ""            # "" = share/osf_viperx/calib/vx300s_mount.yaml
    trajectory_topic: ""
    joint_states_topic: ""
    mode: action              # or continuous
    action_duration: 0.2083333333333333   # s, 50/240 (appendix section 8)
    command_timeout: 0.3      # s, continuous mode: a streamed action (50/240 s) and the jitter
                              # of the next one's arrival
    horizon: 0.2              # s, continuous mode
    waypoint_dt: 0.02         # s
    plan_lead: 0.05           # s, command to push start (planning one takes about 30 ms)
    control_rate: 50.0        # Hz
    stamp_trajectories: true  # false: zero stamps (a controller on another clock)
    body_rate: 10.0           # Hz, /pusher/body (the arm's links, for background masks)
    max_speed: 0.5            # m/s, faster commands are refused
    max_joint_speed: 2.5      # rad/s (the vx300s allows pi)
    workspace: [-0.2, 0.2, -0.2, 0.2]    # m, tip box in the table frame
    push_height: 0.005        # m
    approach_height: 0.08     # m
    transit_speed: 0.6        # rad/s
    ready_xy: [0.0, 0.15]     # m
    max_tracking_error: 0.05  # m
    joint_state_timeout: 0.5  # s
    tool_offset: [0.23, 0.0, 0.0]        # m, pusher tip in the end-effector frame
    start_on_launch: true
    sleep_on_shutdown: true
    park_timeout: 10.0        # s, longest wait for the park on shut-down
