# Source this (bash) to use the built workspace: the venv, then install/ on top of it.
# Discovery stays on this machine unless the caller already chose otherwise.
_osf_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
if [ ! -f "$_osf_root/install/local_setup.bash" ]; then
  echo "osf-push: $_osf_root/install is missing; run 'make setup' first" >&2
  return 1
fi
# shellcheck disable=SC1091
source "$_osf_root/.venv/bin/activate"
export AMENT_PREFIX_PATH="$_osf_root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
COLCON_CURRENT_PREFIX="$_osf_root/install" source "$_osf_root/install/local_setup.bash"
# Console scripts (nodes, generators, trainers) by name, as `ros2 run` would find them.
for _osf_bin in "$_osf_root"/install/*/lib/*/; do
  case ":$PATH:" in *":${_osf_bin%/}:"*) ;; *) PATH="${_osf_bin%/}:$PATH" ;; esac
done
export PATH
unset _osf_bin
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# Fast DDS transports sized for 640x480 frames (see the file's comment), unless chosen already.
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$_osf_root/install/osf_common/share/osf_common/config/fastdds.xml}"
unset _osf_root
