# Sourced by the ROS scripts: bootstrap .venv and keep DDS on this machine.
# ROS_DOMAIN_ID: kept if set, else REPLANNER_DEFAULT_DOMAIN (a script of its own may pick one).
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/setup.sh"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-${REPLANNER_DEFAULT_DOMAIN:-42}}"
export AMENT_PREFIX_PATH="$root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
venv_bin="$root/.venv/bin"

# node_parameters CONFIG [NAME:=VALUE...]: check a parameter file and overrides with
# `replanner params` (exit 2 naming the bad key), and set node_args to the ROS arguments
# that give them to a node (after config/replanner.yaml, before the script's own settings).
node_parameters() {
  local config="$1" checks=() assignment
  shift
  node_args=()
  if [ -n "$config" ]; then node_args+=(--params-file "$(realpath "$config")"); fi
  for assignment in "$@"; do
    checks+=(--param "$assignment")
    node_args+=(-p "$assignment")
  done
  "$venv_bin/replanner" params ${config:+--config "$config"} "${checks[@]}" >/dev/null
}
