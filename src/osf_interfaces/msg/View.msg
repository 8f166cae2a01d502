# One camera's view of the table at one instant, at estimation resolution.

# Calibration name of the camera (the key in calib/*.yaml), e.g. "cam0".
string camera_name

# Colour frame. Encoding rgb8, row-major, height x width pixels.
sensor_msgs/Image image

# Object label image. Encoding mono8, same height and width as image.
# Pixel value 0 is background; value k (1..255) belongs to labels[k - 1].
# An empty mask (width = height = 0) means no segmentation is available for this view.
sensor_msgs/Image mask

# Object name of each non-zero mask value: mask value k is labels[k - 1]. The label "robot"
# marks where the robot shows and no object does: what it hides there is unknown.
string[] labels

# Intrinsics matching image's width and height (pinhole, K in pixels, D plumb_bob).
sensor_msgs/CameraInfo camera_info

# Pose of the camera's OpenCV optical frame (z forward, x right, y down) in the table frame:
# position in metres, orientation a unit quaternion (x, y, z, w).
geometry_msgs/Pose table_from_camera
