# Where the ViperX 300 6DOF's base frame (Interbotix vx300s/base_link) sits on the table: on the
# far (+y) side, 0.24 m from the table centre, its x axis pointing at the cameras' side (-y), so
# the 23 cm pusher reaches the whole default workspace [-0.2, 0.2]^2 held vertical (from 0.26 m
# it misses the far corners at the approach height). The same numbers
# place the simulated arm in the pybullet bridge. Format: calib/README.md.
format_version: 1
frame_id: table
robot_model: vx300s
table_from_base:
  position: [0.0, 0.24, 0.0]                        # metres, base origin on the table top
  orientation: [0.0, 0.0, -0.7071068, 0.7071068]   # yaw -90 deg about the table's z
