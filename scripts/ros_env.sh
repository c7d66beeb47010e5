# Sourced by the ROS scripts: bootstrap .venv and keep DDS on this machine.
# ROS_DOMAIN_ID: kept if set, else REPLANNER_DEFAULT_DOMAIN (a script of its own may pick one).
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/setup.sh"
# DDS stays on this machine unless REPLANNER_DISCOVERY_RANGE says otherwise (SUBNET: the
# hosts of the LAN; with ROS_STATIC_PEERS, the hosts named there too). See docs/ros2.md,
# "Across hosts".
case "${REPLANNER_DISCOVERY_RANGE:-LOCALHOST}" in
  LOCALHOST|SUBNET|OFF|SYSTEM_DEFAULT) ;;
  *) echo "REPLANNER_DISCOVERY_RANGE must be LOCALHOST, SUBNET, OFF or SYSTEM_DEFAULT" >&2; exit 2 ;;
esac
export ROS_AUTOMATIC_DISCOVERY_RANGE="${REPLANNER_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-${REPLANNER_DEFAULT_DOMAIN:-42}}"
export AMENT_PREFIX_PATH="$root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
venv_bin="$root/.venv/bin"

# node_parameters CONFIG [NAME:=VALUE...]: merge a parameter file and overrides into one
# checked file (`replanner params`; exit 2 naming a bad key) and set node_args to the ROS
# arguments that give it to a node. One file under /**, so that what it sets beats
# config/replanner.yaml and the script's own settings (-p after it) beat it. The file is
# named by its content under .cache/params: runs with the same parameters share it.
node_parameters() {
  local config="$1" checks=() assignment text file
  shift
  for assignment in "$@"; do checks+=(--param "$assignment"); done
  text="$("$venv_bin/replanner" params ${config:+--config "$config"} "${checks[@]}")" || exit 2
  file="$root/.cache/params/$(printf '%s\n' "$text" | sha256sum | cut -c1-16).yaml"
  # Written every time (atomically), never trusted because a file of that name exists.
  mkdir -p "$(dirname "$file")"
  printf '%s\n' "$text" > "$file.$$.tmp" && mv "$file.$$.tmp" "$file"
  node_args=(--params-file "$file")
}

# own_settings SCRIPT NAME... -- NAME:=VALUE...: exit 2 for a --param of a setting the
# script makes itself (its own -p comes last and would win without a word).
own_settings() {
  local script="$1" names=() assignment name
  shift
  while [ $# -gt 0 ] && [ "$1" != -- ]; do names+=("$1"); shift; done
  shift
  for assignment in "$@"; do
    for name in "${names[@]}"; do
      if [ "${assignment%%:=*}" = "$name" ]; then
        echo "$script: --param $name: set by this script (see its options)" >&2
        exit 2
      fi
    done
  done
}

# need_file SCRIPT OPTION PATH: exit 2 unless PATH is a readable file.
need_file() {
  if [ ! -f "$3" ] || [ ! -r "$3" ]; then
    echo "$1: $2: no such file: $3" >&2
    exit 2
  fi
}
