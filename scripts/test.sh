#!/usr/bin/env bash
# Run the test suite: bootstraps .venv through scripts/setup.sh, then pytest.
set -euo pipefail
case "${1:-}" in
  -h|--help)
    cat <<'USAGE'
Usage: scripts/test.sh [PYTEST_ARGS...]

Bootstraps .venv (scripts/setup.sh), then runs the whole suite under test/ with pytest.
Extra arguments go to pytest, e.g. scripts/test.sh -k market -x
USAGE
    exit 0 ;;
esac
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/setup.sh"
# Keep DDS on this machine, on a domain of this run's own (tests that spin nodes pick theirs).
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 100) + 100 ))}"
cd "$root"
exec "$root/.venv/bin/python" -m pytest -q -p no:cacheprovider "$root/test" "$@"
