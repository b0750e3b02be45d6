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
# play, record, pub, monitor, ...) on the suite's Fast DDS profile: UDP on 127.0.0.1 only,
# announcements every 1 s (see README, DDS transport). rmw_fastrtps_cpp replaces a profile's
# transports for the LOCALHOST range, so the range becomes SUBNET with this machine as the
# only static peer (the launcher's dds_environment recognises the result and keeps it).
# Left alone: AGVPM_DDS_TRANSPORT=shm, another range, other static peers, a profile or
# transport of your own, another RMW.
_agvpm_profile="$_agvpm_root/install/agvpm_bringup/share/agvpm_bringup/config/fastdds_udp_loopback.xml"
if [ "${AGVPM_DDS_TRANSPORT:-udp}" = udp ] && [ "$ROS_AUTOMATIC_DISCOVERY_RANGE" = LOCALHOST ] \
    && [ "$RMW_IMPLEMENTATION" = rmw_fastrtps_cpp ] && [ -f "$_agvpm_profile" ] \
    && [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}${FASTDDS_DEFAULT_PROFILES_FILE:-}" ] \
    && [ -z "${FASTDDS_BUILTIN_TRANSPORTS:-}" ] \
    && case "${ROS_STATIC_PEERS:-}" in ""|127.0.0.1|localhost) true ;; *) false ;; esac; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="$_agvpm_profile" AGVPM_DDS_PROFILE="$_agvpm_profile"
  export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET ROS_STATIC_PEERS=127.0.0.1
fi
export AGVPM_ROOT="$_agvpm_root"
unset _agvpm_root _agvpm_profile
