#!/usr/bin/env bash
# The paper's evaluation over 10 seeds with baselines; the report in docs/ comes from this.
set -euo pipefail
case "${1:-}" in
  -h|--help)
    cat <<'USAGE'
Usage: scripts/evaluate.sh [--quick] [--out DIR] [--jobs N] [--cache DIR] [--config FILE]

Bootstraps .venv (scripts/setup.sh), then runs `replanner evaluate`: the paper's five
experiments over 10 seeds, with greedy, SSI and OR-Tools baselines on the same maps, on
every core. Figures, CSVs and report.md go to --out (default out/evaluation). Finished
cells are cached under .cache/evaluation, so an interrupted run resumes where it stopped.
The committed report is
  scripts/evaluate.sh --out docs/evaluation      (about 40 min on 2 cores)
and `scripts/evaluate.sh --quick` is the smoke run CI makes (about a minute).
USAGE
    exit 0 ;;
esac
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$root/scripts/setup.sh"
exec "$root/.venv/bin/replanner" evaluate "$@"
