#!/usr/bin/env bash
# Fly one mission as separate processes: the world node and one node per UAV.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/args.sh"
usage() {
  cat <<'USAGE'
Usage: scripts/mission.sh --scenario FILE --out DIR [--planner economic|qlearning]
                          [--config FILE] [--param NAME:=VALUE]... [--timeout SECONDS]
                          [--unsigned] [--allow-incomplete] [--uavs-per-process K]
                          [--record] [-- REPLANNER_ARGS...]

Makes sure the UAV tables are trained (the same cache as `replanner fly`), starts the world
node and the UAV nodes on a DDS domain of its own (kept on this machine), waits for
the mission to end, and writes DIR/result.json, DIR/result.png, DIR/scenario.json, the
timing (DIR/timing.json: wall, ticks/s, market rounds and their latency; DIR/stats: what each UAV node
received and sent, by topic, and its process's CPU) and the nodes' logs under DIR/logs.
Every message is signed: the keys of the world, the operator and each UAV go to DIR/keys
(replanner keys), each node gets its own private key and the roster; --unsigned runs
without (anyone on the domain could then forge messages). It stops every process it
started, by PID.

--uavs-per-process K hosts K UAV nodes in each UAV process, on one executor (as ROS 2
composition does; default 1): each is still a node of its own, with its own table, wallet
and key, and talks to the others only over the topics. The per-node parameters go to
DIR/uav_nodes.yaml, one block per node (uav_0, uav_1, ...).

--record writes DIR/mission.mcap: every message the world node sends and hears, on every
topic of the mission with its ROS 2 type, as `ros2 bag`, Foxglove and the mcap/rosbags
readers open it (`replanner check DIR/mission.mcap` recomputes the metrics from it).

--config FILE is a ROS 2 parameter file over config/replanner.yaml (learning, reward,
market and world blocks, the file `replanner --config` takes); --param NAME:=VALUE sets one
parameter (e.g. --param world.rate:=5). Both are checked first, merged into
DIR/params.yaml, and given to the training of the tables and to every node (the script's
own settings, such as world.scenario_file, come last and win).
Arguments after -- go to `replanner tables` (e.g. -- --episodes 5000).

The nodes fly copies of the tables, in DIR/tables: what a UAV learns online (--param
learning:=true) stays there and never changes the cache.

Exit codes: 0 the mission completed (or ended with POIs left, with --allow-incomplete);
1 it did not finish within --timeout (default 300 s), the world failed, a node refused
its input or every UAV process died (one dying loses its UAVs: the swarm flies on); 2 bad arguments,
parameters or scenario; 3 it ended with POIs left; 4 the contract audit found market
breaches.
USAGE
}
scenario='' out='' planner=economic timeout=300 signed=true config='' allow=() per_process=1
params=() record=false
while [ $# -gt 0 ]; do
  case "$1" in
    -h|--help) usage; exit 0 ;;
    --scenario) scenario="$(value mission.sh --scenario "a file" "${@:2}")"; shift 2 ;;
    --out) out="$(value mission.sh --out "a directory" "${@:2}")"; shift 2 ;;
    --planner) planner="$(value mission.sh --planner "a name" "${@:2}")"; shift 2 ;;
    --timeout) timeout="$(value mission.sh --timeout "seconds" "${@:2}")"; shift 2 ;;
    --unsigned) signed=false; shift ;;
    --allow-incomplete) allow=(--allow-incomplete); shift ;;
    --record) record=true; shift ;;
    --uavs-per-process) per_process="$(value mission.sh --uavs-per-process "a number" "${@:2}")"; shift 2 ;;
    --config) config="$(value mission.sh --config "a file" "${@:2}")"; shift 2 ;;
    --param) params+=(--param "$(value mission.sh --param "NAME:=VALUE" "${@:2}")"); shift 2 ;;
    --) shift; break ;;
    *) echo "mission.sh: unknown argument: $1" >&2; usage >&2; exit 2 ;;
  esac
done
[ -n "$scenario" ] && [ -n "$out" ] || { echo "mission.sh: --scenario and --out are required" >&2; exit 2; }
case "$planner" in economic|qlearning) ;; *) echo "mission.sh: --planner must be economic or qlearning" >&2; exit 2 ;; esac
timeout="$(whole mission.sh --timeout "$timeout" 1)"
if [ -e "$out" ] && [ ! -d "$out" ]; then
  echo "mission.sh: --out: $out is a file, not a directory" >&2; exit 2
fi
if $record && [ -d "$out/mission.mcap" ]; then
  echo "mission.sh: --record: $out/mission.mcap is a directory" >&2; exit 2
fi
per_process="$(whole mission.sh --uavs-per-process "$per_process" 1)"
# A domain of this run's own, so that parallel missions never hear each other.
export REPLANNER_DEFAULT_DOMAIN=$(( $$ % 90 + 110 ))
source "$(dirname "${BASH_SOURCE[0]}")/ros_env.sh"

own_settings mission.sh world.scenario_file world.planner world.out_dir world.exit_on_done \
  world.key_file world.roster_file world.record uav_id planner table scenario_file exit_on_done key_file \
  roster_file stats_file -- "${params[@]}"
# Check the parameters and the scenario before anything is made or started.
staged="$(mktemp -d)"
trap 'rm -rf "$staged"' EXIT
"$venv_bin/replanner" params ${config:+--config "$config"} "${params[@]}" \
  --out "$staged/params.yaml" >/dev/null
"$venv_bin/replanner" scenario --scenario "$scenario" --out "$staged/scenario.json" >/dev/null
mkdir -p "$out/logs"
out="$(realpath "$out")"
mv "$staged/params.yaml" "$staged/scenario.json" "$out/"
rm -rf "$staged"
trap - EXIT
cache="$("$venv_bin/replanner" tables --scenario "$out/scenario.json" --planner "$planner" \
  --config "$out/params.yaml" "$@")"
rm -rf "$out/tables"
cp -r "$cache" "$out/tables"
tables="$out/tables"
uavs="$("$venv_bin/python" -c 'import json,sys; print(len(json.load(open(sys.argv[1]))["uav_starts"]))' "$out/scenario.json")"
rm -f "$out/result.json" "$out/result.png" "$out/mission.mcap"
rm -rf "$out/stats"
world_keys=()
if $signed; then
  "$venv_bin/replanner" keys --scenario "$out/scenario.json" --out "$out/keys" >/dev/null
  world_keys=(-p "world.key_file:=$out/keys/world.key" -p "world.roster_file:=$out/keys/roster.json")
fi
$record && world_keys+=(-p "world.record:=$out/mission.mcap")

pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
  for pid in "${pids[@]}"; do
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$pid" 2>/dev/null || true
  done
}
trap cleanup EXIT
trap 'exit 130' INT TERM

"$venv_bin/world_node" --ros-args --params-file "$root/config/replanner.yaml" \
  --params-file "$out/params.yaml" \
  -p "world.scenario_file:=$out/scenario.json" -p "world.planner:=$planner" \
  -p "world.out_dir:=$out" -p world.exit_on_done:=true "${world_keys[@]}" \
  >"$out/logs/world.log" 2>&1 &
world=$!
pids+=("$world")
# One parameter block per UAV node (the script's own settings: they come last and win).
nodes_yaml="$out/uav_nodes.yaml"
for ((u = 0; u < uavs; u++)); do
  printf 'uav_%d:\n  ros__parameters:\n    uav_id: %d\n    planner: %s\n' "$u" "$u" "$planner"
  printf '    table: "%s"\n    scenario_file: "%s"\n    exit_on_done: true\n' \
    "$tables/uav_$u.npz" "$out/scenario.json"
  printf '    stats_file: "%s"\n' "$out/stats/uav_$u.json"
  if $signed; then
    printf '    key_file: "%s"\n    roster_file: "%s"\n' "$out/keys/uav_$u.key" \
      "$out/keys/roster.json"
  fi
done > "$nodes_yaml.tmp"
mv "$nodes_yaml.tmp" "$nodes_yaml"
hosts=()    # per UAV process: the first and last UAV it hosts
for ((first = 0; first < uavs; first += per_process)); do
  last=$(( first + per_process - 1 < uavs - 1 ? first + per_process - 1 : uavs - 1 ))
  names="uav_$first" log="uav_$first"
  for ((u = first + 1; u <= last; u++)); do names+=",uav_$u"; done
  [ "$last" -gt "$first" ] && log="uav_$first-$last"
  "$venv_bin/uav_node" --nodes "$names" --ros-args --params-file "$root/config/replanner.yaml" \
    --params-file "$out/params.yaml" --params-file "$nodes_yaml" >"$out/logs/$log.log" 2>&1 &
  pids+=("$!")
  hosts+=("$first:$last:$log")
done
echo "mission.sh: world pid $world, $uavs UAVs in ${#hosts[@]} processes, ROS_DOMAIN_ID=$ROS_DOMAIN_ID" >&2

# A UAV process that refused its parameters or input (exit 2) means the mission cannot be
# what was asked for: stop. One that dies otherwise loses its UAVs, which the swarm flies
# on without (the world re-places their contracts); only when every one is gone, stop.
declare -A ended=()
uav_failed() {
  local h code failed=0 first last log who
  for ((h = 0; h < ${#hosts[@]}; h++)); do
    IFS=: read -r first last log <<<"${hosts[h]}"
    who="UAVs $first-$last"
    [ "$first" -eq "$last" ] && who="UAV $first"
    if [ -z "${ended[$h]:-}" ] && ! kill -0 "${pids[h + 1]}" 2>/dev/null; then
      code=0
      wait "${pids[h + 1]}" || code=$?
      ended[$h]=$code
      if [ "$code" -eq 2 ]; then
        echo "mission.sh: the process of $who refused its input (exit 2); see $out/logs/$log.log" >&2
        return 0
      elif [ "$code" -ne 0 ]; then
        echo "mission.sh: the process of $who died (exit $code); the swarm flies on without it" >&2
      fi
    fi
  done
  for code in "${ended[@]}"; do [ "$code" -ne 0 ] && failed=$((failed + 1)); done
  if [ "$failed" -eq "${#hosts[@]}" ]; then
    echo "mission.sh: every UAV process died; see $out/logs" >&2
    return 0
  fi
  return 1
}
deadline=$(( SECONDS + timeout ))
while kill -0 "$world" 2>/dev/null; do
  if [ "$SECONDS" -ge "$deadline" ]; then
    echo "mission.sh: the mission did not finish within ${timeout} s (logs in $out/logs)" >&2
    exit 1
  fi
  if uav_failed; then exit 1; fi
  sleep 0.2
done
status=0
wait "$world" || status=$?
if [ "$status" -ne 0 ] || [ ! -s "$out/result.json" ]; then
  echo "mission.sh: the world node failed (exit $status); see $out/logs/world.log" >&2
  exit 1
fi
"$venv_bin/replanner" outcome "$out/result.json" "${allow[@]}"
