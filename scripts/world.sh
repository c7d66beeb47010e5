#!/usr/bin/env bash
# Start the world node (one mission, lock-step) in the foreground.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/args.sh"
usage() {
  cat <<'USAGE'
Usage: scripts/world.sh --scenario FILE [--planner NAME] [--out DIR] [--exit-on-done]
                        [--config FILE] [--param NAME:=VALUE]... [-- ROS_ARGS...]

Starts the replanner_world node with config/replanner.yaml. It waits for every UAV of the
scenario to send a heartbeat, runs the mission, and writes DIR/result.json and
DIR/result.png. DDS stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) on
ROS_DOMAIN_ID (default 42); start the UAVs (scripts/uav.sh) on the same domain.
--config FILE is a ROS 2 parameter file over config/replanner.yaml (the file `replanner
--config` takes) and --param NAME:=VALUE sets one parameter, e.g. --param world.rate:=5;
both are checked first (exit 2 naming a bad key). Arguments after -- go to the node as
they are.
USAGE
}
scenario='' planner=economic out='' exit_on_done=false config='' params=()
while [ $# -gt 0 ]; do
  case "$1" in
    -h|--help) usage; exit 0 ;;
    --scenario) scenario="$(value world.sh --scenario "a file" "${@:2}")"; shift 2 ;;
    --planner) planner="$(value world.sh --planner "a name" "${@:2}")"; shift 2 ;;
    --out) out="$(value world.sh --out "a directory" "${@:2}")"; shift 2 ;;
    --exit-on-done) exit_on_done=true; shift ;;
    --config) config="$(value world.sh --config "a file" "${@:2}")"; shift 2 ;;
    --param) params+=("$(value world.sh --param "NAME:=VALUE" "${@:2}")"); shift 2 ;;
    --) shift; break ;;
    *) echo "world.sh: unknown argument: $1" >&2; usage >&2; exit 2 ;;
  esac
done
[ -n "$scenario" ] || { echo "world.sh: --scenario is required" >&2; exit 2; }
source "$(dirname "${BASH_SOURCE[0]}")/ros_env.sh"
need_file world.sh --scenario "$scenario"
own_settings world.sh world.scenario_file world.planner world.out_dir world.exit_on_done \
  -- "${params[@]}"
node_parameters "$config" "${params[@]}"
# An empty -p value is not a parameter override rcl accepts: give out_dir only when set.
out_args=()
if [ -n "$out" ]; then out_args=(-p "world.out_dir:=$(realpath -m "$out")"); fi
exec "$venv_bin/world_node" --ros-args --params-file "$root/config/replanner.yaml" \
  "${node_args[@]}" -p "world.scenario_file:=$(realpath "$scenario")" -p "world.planner:=$planner" \
  "${out_args[@]}" -p "world.exit_on_done:=$exit_on_done" "$@"
