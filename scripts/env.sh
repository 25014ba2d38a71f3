# Sourced by every pcatmd entry script: the venv on PATH, the ament index pointing at it, and
# DDS kept on loopback (REFERENCE §5). A caller may pin ROS_DOMAIN_ID; otherwise a per-process
# one is chosen so that parallel runs on one machine never talk to each other.
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export VIRTUAL_ENV="$ROOT/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# ROS 2 docs: on Linux, domain IDs 0-101 are the safe range (higher ones can hit ephemeral ports);
# pcatmd runs take 51-100, test runs 1-50 (scripts/test).
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 50) + 51 ))}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export MPLBACKEND=Agg
# Fast DDS profile of every ROS process started from here, the ros2 daemon and CLI included
# (pcatmd_control/nodes/fastdds_discovery.xml: fast announcements, topics over UDP on 127.0.0.1;
# a participant on the default profile takes topics over shared memory, and sending to it could
# stall a node 333 ms). The nodes pick it by themselves when it is not set.
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$ROOT/pcatmd_control/pcatmd_control/nodes/fastdds_discovery.xml}"
# PCATMD_NETWORK=subnet (docs/nodes.md, "An ATMD per computer"): discovery on the subnet and the
# profile that sends topics on every interface (pcatmd_control/graph/network.py), for this shell too.
if [ "${PCATMD_NETWORK:-loopback}" = subnet ]; then
  export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
  case "$FASTRTPS_DEFAULT_PROFILES_FILE" in
    */fastdds_discovery.xml) export FASTRTPS_DEFAULT_PROFILES_FILE="$ROOT/pcatmd_control/pcatmd_control/nodes/fastdds_subnet.xml" ;;
  esac
fi
export PCATMD_ROOT="$ROOT"
