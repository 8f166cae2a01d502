cmake_minimum_required(VERSION 3.16)
project(osf_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/View.msg"
  "msg/Observation.msg"
  "msg/CalibratedCamera.msg"
  "msg/CameraCalibration.msg"
  "msg/LightEstimate.msg"
  "msg/ObjectState.msg"
  "msg/SceneState.msg"
  "msg/MaskLabels.msg"
  "msg/PusherStatus.msg"
  "srv/ResetEpisode.srv"
  "srv/EstimateLight.srv"
  "srv/SetGoalFromImage.srv"
  "srv/Calibrate.srv"
  "action/PushToGoal.action"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs sensor_msgs
)

# The numpy conversions and the calibration file format belong with the messages they describe:
# install them into the generated Python package (osf_interfaces.arrays,
# .conversions, .calibration_file).
find_package(ament_cmake_python REQUIRED)
install(FILES osf_interfaces_py/arrays.py osf_interfaces_py/conversions.py
  osf_interfaces_py/calibration_file.py
  DESTINATION "${PYTHON_INSTALL_DIR}/${PROJECT_NAME}")

ament_export_dependencies(rosidl_default_runtime)
ament_package()
