# Sourced by the ROS scripts: bootstrap .venv and keep DDS on this machine.
# ROS_DOMAIN_ID: kept if set, else REPLANNER_DEFAULT_DOMAIN (a script of its own may pick one).
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/setup.sh"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-${REPLANNER_DEFAULT_DOMAIN:-42}}"
export AMENT_PREFIX_PATH="$root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
venv_bin="$root/.venv/bin"
