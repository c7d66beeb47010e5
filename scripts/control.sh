#!/usr/bin/env bash
# Start or reset the mission of a running world node, as the operator.
set -euo pipefail
case "${1:-}" in
  -h|--help|'')
    cat <<'USAGE'
Usage: scripts/control.sh start|reset [--keys DIR] [--timeout SECONDS]

Publishes a control message on world/control for the world's current mission epoch (read
from world/state), signed with DIR/operator.key (the keys of `replanner keys`, e.g. the
DIR/keys of scripts/mission.sh), and waits until the world acted on it. Without --keys the
command is unsigned (a world without keys takes it; a signed world refuses it). Uses
ROS_DOMAIN_ID (default 42) and keeps DDS on this machine.
USAGE
    [ -n "${1:-}" ] && exit 0 || exit 2 ;;
esac
source "$(dirname "${BASH_SOURCE[0]}")/ros_env.sh"
exec "$venv_bin/world_control" "$@"
