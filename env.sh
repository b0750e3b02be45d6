# Source this file to enter the agvpm environment:  source env.sh
# (bash). It activates the virtualenv, makes the built workspace visible to ROS and
# sets the ROS defaults agvpm is tested with.
_agvpm_root=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
if [ ! -f "$_agvpm_root/install/setup.bash" ]; then
  echo "agvpm: not set up yet; run: make setup" >&2
  return 1 2>/dev/null || exit 1
fi
export VIRTUAL_ENV="$_agvpm_root/.venv"
case ":$PATH:" in *":$VIRTUAL_ENV/bin:"*) ;; *) export PATH="$VIRTUAL_ENV/bin:$PATH" ;; esac
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
# colcon's setup script adds the workspace packages (PYTHONPATH, AMENT_PREFIX_PATH, ...).
COLCON_TRACE=${COLCON_TRACE:-} COLCON_CURRENT_PREFIX="$_agvpm_root/install" . "$_agvpm_root/install/setup.sh"
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
# Only hear nodes on this machine unless the user says otherwise (see README, Security).
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
# Every agvpm process of this machine (the launcher's and the tools you start yourself:
# play, record, pub, monitor, ...) gets the launcher's DDS setting, by the launcher's own
# rule (agvpm_bringup.tools.launch.dds_environment): on LOCALHOST, the suite's Fast DDS
# profile (UDP on 127.0.0.1 only, announcements every 1 s; see README, DDS transport).
eval "$(python -c 'from agvpm_bringup.tools.launch import dds_shell_exports as f; print(f())' \
  2>/dev/null)" || true
export AGVPM_ROOT="$_agvpm_root"
unset _agvpm_root
