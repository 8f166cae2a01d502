# Parameters of the planner node (descriptions: the node's declared parameters). MPPI numbers are
# the appendix's (section 5).
/planner:
  ros__parameters:
    preset: full              # dynamics/propnet.<preset>.pt in the cache
    model_path: ""            # or an explicit model file
    mode: closed_loop         # or open_loop (plan once, play the sequence)
    horizon: 30
    samples: 0                # 0 = 800 for 3 objects, 400 for 2 and 4
    gamma: 10.0
    noise_variance: 0.04
    beta: 0.5
    action_limit: 0.3         # m/s per axis
    cost_scale: median        # costs over gamma: (c - min) / (median - min); or range (max - min)
    iterations: 2             # closed loop: MPPI updates per replan (appendix: 1)
    look_ahead: true          # closed loop: the first while the world executes (ours)
    scene_samples: 400        # closed loop, looking ahead: the update after the scene (ours);
                              # 0 = samples (800 x 30: 0.69-0.76 s an update, 400: 0.33 s)
    ahead_chunk: 100          # looking ahead: sequences between looks for the scene, which
                              # cuts the look-ahead short (ours)
    final_weight: 1.0
    orientation_weight: 0.0   # m of cost per rad
    approach_weight: 0.3      # m of cost per m from the pusher to the push spot
    open_loop_iterations: 10
    seed: 0
    timing: lockstep          # the world's: lockstep (simulator) or continuous (real rig)
    scene_timeout: 1.0        # continuous: s without a fresh scene -> stop the pusher
    pusher_timeout: 1.0       # continuous: s before a /pusher/state is too old to plan from
    stamp_tolerance: 0.05     # s: a pusher state this close to a scene's stamp is its
    resend_after: 3.0         # lockstep: s before an unexecuted command is sent again
    wait_warning: 10.0        # lockstep: s without a newer scene before the wait is logged
    plan_actions: 2           # continuous: actions sent of each plan before the next; 0 = all
                              # (validation seed 100, offline: 1 and 2 alike, 4 worse)
    max_speed: 0.45           # m/s, never commanded faster
    episode_actions: 50
    position_tolerance: 0.0   # m; 0 = run all actions
    torch_threads: 1          # 2 made replans 3x slower (OpenMP teams of several executor threads)
