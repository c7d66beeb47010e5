#!/usr/bin/env bash
# Create or update .venv at the repository root with the pinned dependencies and the
# three REPlanner packages installed editable. Idempotent: a second run only checks.
set -euo pipefail
usage() {
  cat <<'USAGE'
Usage: scripts/setup.sh [--help]

Makes .venv at the repository root (Python 3.11), installs requirements.txt and the
packages under src/ editable, so that .venv/bin/replanner exists. Safe to run again.
USAGE
}
case "${1:-}" in
  -h|--help) usage; exit 0 ;;
  '') ;;
  *) echo "setup.sh: unknown argument: $1" >&2; usage >&2; exit 2 ;;
esac

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
python="${PYTHON:-python3}"
stamp="$venv/.replanner-setup"
# The stamp records what was installed; a change to any of these inputs reinstalls.
want="$(cat "$root/requirements.txt" "$root"/src/*/setup.py "$root"/src/*/pyproject.toml \
  | sha256sum | cut -d' ' -f1)"

if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -x "$venv/bin/replanner" ]; then
  exit 0
fi
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade 'pip<27'
"$venv/bin/python" -m pip install --quiet -r "$root/requirements.txt"
"$venv/bin/python" -m pip install --quiet --no-deps --no-build-isolation \
  -e "$root/src/replanner_msgs_py" -e "$root/src/replanner_world" -e "$root/src/replanner_uav"
echo "$want" > "$stamp"
echo "setup.sh: .venv ready at $venv" >&2
