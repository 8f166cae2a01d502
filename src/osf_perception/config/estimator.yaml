# Parameters of the estimator node; the searches are the appendix's (section 3.1, masks in all
# frames) but for the initial one's iterations: 0 starts from the triangulated, yaw-swept mask
# centroids with no joint search (ours; the appendix's 10 returned that start unchanged in the
# estimation benchmark, for 26.6 s), and the refinement after it; tracking adds ours (separable
# runs, start turns, the rest prior). For masks in the
# first frame only: initial 1000 x 20, tracking 500 x 2 with loss mse, tracking.image_size 32
# and tracking.separable false, with background_dir set (the appearance loss renders over it).
/estimator:
  ros__parameters:
    objects: ["003_cracker_box", "006_mustard_bottle", "010_potted_meat_can"]
    model_dir: ""             # "" = $OSF_PUSH_CACHE/kiloosf (~/.cache/osf-push/kiloosf)
    preset: quick             # quick or full models
    background_dir: ""        # <camera>.png empty-table captures; "" = none
    background_topic: false   # true: the captures from the latched /cameras/<cam>/background
    cameras: ["cam0", "cam1", "cam2"]
    seed: 0
    lost_after: 0.3           # (1 - IoU) per object: half of it = a stray object, searched again
    start_turns: [-15.0, 15.0] # degrees: tracking's start also tries each object so turned
    still_below: 0.002        # m: an object whose masks' centre moved less is tracked at
    still_sigma: 0.3          # this fraction of tracking.sigma (ours); still_below 0 = off
    state_file: estimator/last_scene.json   # in the cache: a restarted estimator's warm start
    warm_start_age: 30.0      # s; an older kept estimate is not used
    torch_threads: 1          # 0 = one per core. 1: the planner looks ahead on the other core
                              # meanwhile (with 0: 0.64 -> 1.44 s per estimate, closed loop)
    overlay_period: 0.0       # s between streamed debug overlays; 0 = only on request
    initial.sigma: 0.2
    initial.population: 500
    initial.iterations: 0     # 0 = no joint search (ours); the appendix: 10
    initial.loss: iou
    initial.image_size: 0     # 0 = as observed
    initial.per_object: false # the paper's joint search over all objects
    initial.separable: false
    initial.yaw_sweep: 0
    initial.rest_prior: 0.0
    refine.enabled: true      # ours: a narrow per-object search after the initial one
    refine.sigma: 0.01
    refine.population: 16
    refine.iterations: 8
    refine.loss: iou
    refine.image_size: 0
    refine.per_object: true
    refine.separable: false
    refine.yaw_sweep: 24       # ours: yaws tried per object about the refined estimate
    refine.rest_prior: 0.0    # free: the prior cost the first estimate 0.06 cm (estimation)
    tracking.sigma: 0.01
    tracking.population: 50
    tracking.iterations: 2
    tracking.loss: iou
    tracking.image_size: 0
    tracking.per_object: false
    tracking.separable: true  # ours: 3 searches of 7-D in the renders of one 21-D search
    tracking.yaw_sweep: 0
    tracking.rest_prior: 3.0  # ours: objects rest on the table (also in strays' searches);
                              # 0 = the appendix's free 6-DoF
    prior.sigma: 0.05         # from a detector's poses on /osf/prior (appendix section 7)
    prior.population: 15
    prior.iterations: 125
    prior.loss: iou
    prior.image_size: 0
    prior.per_object: false
    prior.separable: false
    prior.yaw_sweep: 0
    prior.rest_prior: 0.0
    light.model: sim          # sim, real or none; light.sigma, .population and .iterations
                              # default by model (sim 0.8 / 50 / 3, real 7.5 / 15 / 50)
