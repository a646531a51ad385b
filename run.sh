#!/usr/bin/env bash
# One entry point that creates its own environment: a venv in .venv (or $OVERTAKE_VENV) with the
# project installed from pyproject.toml under the exact pins of constraints.txt (torch is the
# CPU wheel, never a CUDA download). Re-installs only when pyproject.toml/constraints.txt change.
#
#   ./run.sh leaderboard [options]   the main job: every policy x every env -> results/
#   ./run.sh test [pytest args]      the test suite (fast by default; -m slow for the slow ones)
#   ./run.sh bench <name> [args]     a benchmark script: env_speed, planner_speed, ...
#   ./run.sh bench-cli <args>        any overtake-bench subcommand (train, reproduce, table1, ...)
set -euo pipefail
cd "$(dirname "$0")"
VENV="${OVERTAKE_VENV:-.venv}"
PYTHON="${PYTHON:-python3}"
stamp="$VENV/.installed-$(cat pyproject.toml constraints.txt | sha256sum | cut -c1-16)"
if [ ! -f "$stamp" ]; then
  echo "[run.sh] creating $VENV and installing overtake-env (pinned by constraints.txt)" >&2
  "$PYTHON" -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --upgrade "pip>=24"
  "$VENV/bin/python" -m pip install -q -c constraints.txt -e '.[test]'
  rm -f "$VENV"/.installed-*
  touch "$stamp"
fi
cmd="${1:-}"
[ $# -gt 0 ] && shift
case "$cmd" in
  test) exec "$VENV/bin/python" -m pytest "$@" ;;
  leaderboard) exec "$VENV/bin/python" -m benchmarks.cli leaderboard "$@" ;;
  bench) name="$1"; shift; exec "$VENV/bin/python" -m "benchmarks.$name" "$@" ;;
  bench-cli) exec "$VENV/bin/python" -m benchmarks.cli "$@" ;;
  python) exec "$VENV/bin/python" "$@" ;;
  *) echo "usage: ./run.sh {leaderboard|test|bench NAME|bench-cli ARGS|python ARGS}" >&2; exit 2 ;;
esac
