#!/usr/bin/env bash
# Start one UAV node in the foreground.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/args.sh"
usage() {
  cat <<'USAGE'
Usage: scripts/uav.sh --scenario FILE --id N --table FILE.npz [--planner NAME]
                      [--exit-on-done] [--config FILE] [--param NAME:=VALUE]...
                      [-- ROS_ARGS...]

Starts UAV N of the scenario as its own replanner_uav node (named uav_N), flying with its
Q-table (as `replanner train` or `replanner tables` made it) and config/replanner.yaml.
--config and --param as for scripts/world.sh. Same DDS settings as scripts/world.sh
(ROS_DOMAIN_ID, default 42).
USAGE
}
scenario='' id='' table='' planner=economic exit_on_done=false config='' params=()
while [ $# -gt 0 ]; do
  case "$1" in
    -h|--help) usage; exit 0 ;;
    --scenario) scenario="$(value uav.sh --scenario "a file" "${@:2}")"; shift 2 ;;
    --id) id="$(value uav.sh --id "a number" "${@:2}")"; shift 2 ;;
    --table) table="$(value uav.sh --table "a file" "${@:2}")"; shift 2 ;;
    --planner) planner="$(value uav.sh --planner "a name" "${@:2}")"; shift 2 ;;
    --exit-on-done) exit_on_done=true; shift ;;
    --config) config="$(value uav.sh --config "a file" "${@:2}")"; shift 2 ;;
    --param) params+=("$(value uav.sh --param "NAME:=VALUE" "${@:2}")"); shift 2 ;;
    --) shift; break ;;
    *) echo "uav.sh: unknown argument: $1" >&2; usage >&2; exit 2 ;;
  esac
done
[ -n "$scenario" ] && [ -n "$table" ] || { echo "uav.sh: --scenario and --table are required" >&2; exit 2; }
id="$(whole uav.sh --id "$id" 0)"
source "$(dirname "${BASH_SOURCE[0]}")/ros_env.sh"
need_file uav.sh --scenario "$scenario"
need_file uav.sh --table "$table"
own_settings uav.sh uav_id planner table scenario_file exit_on_done -- "${params[@]}"
node_parameters "$config" "${params[@]}"
exec "$venv_bin/uav_node" --ros-args -r "__node:=uav_$id" \
  --params-file "$root/config/replanner.yaml" "${node_args[@]}" -p "uav_id:=$id" -p "planner:=$planner" \
  -p "table:=$(realpath "$table")" -p "scenario_file:=$(realpath "$scenario")" \
  -p "exit_on_done:=$exit_on_done" "$@"
