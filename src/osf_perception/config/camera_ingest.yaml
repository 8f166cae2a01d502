# Parameters of the camera_ingest node (descriptions: the node's declared parameters).
/camera_ingest:
  ros__parameters:
    cameras: ["cam0", "cam1", "cam2"]
    calibration_file: ""      # calib/*.yaml; "" = wait for /osf/calibration
    source: topics            # topics (/cameras/<cam>/image_raw) or opencv
    opencv_sources: [""]      # opencv: one device / video file / image folder per camera
    opencv_rate: 5.0
    mask_source: topic        # topic, background or none
    mask_frames: all          # all, or first (then the estimator tracks by appearance)
    background_dir: ""        # background: <camera>.png empty-table captures; "" = the
                              # latched /cameras/<cam>/background (the pybullet bridge's)
    robot_in_masks: true      # ours: the robot's silhouette labelled "robot" where no object
                              # shows, counted for no object by the estimator
    pusher_radius: 0.015      # the pusher's silhouette about /pusher/state (kept out of
    pusher_length: 0.12       # background masks, labelled robot), m
    body_margin: 0.01         # added to the arm's capsules on /pusher/body, m
    width: 128                # estimation resolution (appendix section 3)
    height: 128
    stamp_tolerance: 0.05     # s
    timeout: 1.0              # s
    min_views: 0              # 0 = all cameras
