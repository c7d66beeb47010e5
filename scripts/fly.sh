#!/usr/bin/env bash
# The main job: fly the paper's case study in-process with the economic planner.
set -euo pipefail
case "${1:-}" in
  -h|--help)
    cat <<'USAGE'
Usage: scripts/fly.sh [REPLANNER_FLY_ARGS...]

Bootstraps .venv (scripts/setup.sh), trains the UAV tables if none are cached (about 10 s),
then flies the case study (config/case_study.yaml: 40x40, 3 UAVs, 20 POIs) with the
economic planner and writes out/case_study/economic.json and economic.png in the
repository (paths you give are taken from where you are).
Extra arguments go to `replanner fly`, and override the defaults, e.g.
  scripts/fly.sh --planner qlearning --out out/case_study/qlearning.json
USAGE
    exit 0 ;;
esac
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/setup.sh"
exec "$root/.venv/bin/replanner" fly --scenario "$root/config/case_study.yaml" \
  --planner economic --out "$root/out/case_study/economic.json" "$@"
