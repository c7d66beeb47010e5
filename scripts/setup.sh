#!/usr/bin/env bash
# Create or update .venv at the repository root with the pinned dependencies and the
# three REPlanner packages installed editable. Idempotent: a second run only checks.
set -euo pipefail
usage() {
  cat <<'USAGE'
Usage: scripts/setup.sh [--reinstall]

Makes .venv at the repository root (Python 3.11), installs requirements.txt and the
packages under src/ editable, so that .venv/bin/replanner exists. Safe to run again: it
does nothing when the venv is up to date (--reinstall runs every stage anyway). It prints
one line per stage; the installers' output goes to .venv/setup.log, and is shown only
when a stage fails or pip warns.
USAGE
}
force=false
case "${1:-}" in
  -h|--help) usage; exit 0 ;;
  --reinstall) force=true ;;
  '') ;;
  *) echo "setup.sh: unknown argument: $1" >&2; usage >&2; exit 2 ;;
esac

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
python="${PYTHON:-python3}"
stamp="$venv/.replanner-setup"
log="$venv/setup.log"
# The stamp records what was installed; a change to any of these inputs reinstalls.
want="$(cat "$root/requirements.txt" "$root"/src/*/setup.py "$root"/src/*/pyproject.toml \
  | sha256sum | cut -d' ' -f1)"

if ! $force && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] \
    && [ -x "$venv/bin/replanner" ]; then
  exit 0
fi

# stage TEXT COMMAND...: one line, the command's output to the log; on failure the log's
# end, and pip's own warnings (lines "WARNING: ...") even on success.
stage() {
  local text="$1" output="$log.stage"
  shift
  echo "setup.sh: $text" >&2
  echo "== $text" >>"$log"
  if ! "$@" >"$output" 2>&1; then
    cat "$output" >>"$log"
    tail -n 40 "$output" >&2
    echo "setup.sh: failed: $text (the whole output: $log)" >&2
    exit 1
  fi
  # pip's own warnings show, but never screens of them: a misconfigured index warns once
  # per package.
  local warned
  warned="$(grep -cE '^(WARNING|ERROR):' "$output" || true)"
  if [ "$warned" -gt 0 ]; then
    grep -m 1 -E '^(WARNING|ERROR):' "$output" >&2
    if [ "$warned" -gt 1 ]; then
      echo "setup.sh: pip warned $((warned - 1)) more times in this stage; see $log" >&2
    fi
  fi
  cat "$output" >>"$log" && rm -f "$output"
}

mkdir -p "$venv"
: >"$log"
if [ ! -x "$venv/bin/python" ]; then
  stage "creating $venv" "$python" -m venv "$venv"
fi
stage 'updating pip' "$venv/bin/python" -m pip install --upgrade 'pip<27'
stage 'installing the pinned dependencies (requirements.txt)' \
  "$venv/bin/python" -m pip install -r "$root/requirements.txt"
stage 'installing the REPlanner packages (editable)' \
  "$venv/bin/python" -m pip install --no-deps --no-build-isolation \
  -e "$root/src/replanner_msgs_py" -e "$root/src/replanner_world" -e "$root/src/replanner_uav"
echo "$want" > "$stamp"
echo "setup.sh: .venv ready at $venv" >&2
