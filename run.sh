#!/usr/bin/env bash
# One entry point that creates its own environment: a venv in .venv (or $OVERTAKE_VENV) with the
# project installed from pyproject.toml under the exact pins of constraints.txt (torch is the
# CPU wheel, never a CUDA download). Re-installs only when pyproject.toml/constraints.txt change.
#
#   ./run.sh leaderboard [options]   the main job: every policy x every env on the test seeds ->
#                                    runs/leaderboard/<UTC time>/ (untracked), then a check against
#                                    the committed results/leaderboard.csv (exit status 0 iff it
#                                    reproduced); --update-reference rewrites results/
#   ./run.sh test [pytest args]      the test suite (fast by default; -m slow for the slow ones)
#   ./run.sh lint [paths]            ruff check (the rules in pyproject.toml) over the tree or paths
#   ./run.sh bench <name> [args]     a benchmark script: env_speed, planner_speed, ...
#   ./run.sh bench-cli <args>        any overtake-bench subcommand (train, reproduce, table1, ...)
#   ./run.sh zoo <rl_zoo3 args>      RL Baselines3 Zoo (rl_zoo3 train/enjoy/...) in its own venv
#                                    .venv-zoo (or $OVERTAKE_ZOO_VENV), pinned by constraints.txt
#                                    plus constraints-zoo.txt; `train` gets
#                                    --conf-file benchmarks/rl_zoo/<algo>.yml unless one is given
set -euo pipefail
cd "$(dirname "$0")"
VENV="${OVERTAKE_VENV:-.venv}"
ZOO_VENV="${OVERTAKE_ZOO_VENV:-.venv-zoo}"
PYTHON="${PYTHON:-python3}"

# ensure_venv DIR FILE... -- PIP_ARGS...
# Creates the venv DIR and runs `pip install PIP_ARGS` in it, unless its stamp file (named by a
# hash of FILE...) shows that the install already ran with these exact files.
ensure_venv() {
  local venv="$1" files=()
  shift
  while [ "$1" != "--" ]; do files+=("$1"); shift; done
  shift
  local stamp="$venv/.installed-$(cat "${files[@]}" | sha256sum | cut -c1-16)"
  if [ ! -f "$stamp" ]; then
    echo "[run.sh] creating $venv and installing $* (pinned by ${files[*]})" >&2
    "$PYTHON" -m venv "$venv"
    "$venv/bin/python" -m pip install -q --upgrade "pip>=24"
    "$venv/bin/python" -m pip install -q "$@"
    rm -f "$venv"/.installed-*
    touch "$stamp"
  fi
}

cmd="${1:-}"
[ $# -gt 0 ] && shift
if [ "$cmd" = zoo ]; then
  ensure_venv "$ZOO_VENV" pyproject.toml constraints.txt constraints-zoo.txt -- \
    -c constraints.txt -c constraints-zoo.txt -e . rl_zoo3 seaborn requests
  if [ "${1:-}" = train ]; then
    algo=ppo conf=""
    for ((i = 2; i <= $#; i++)); do
      case "${!i}" in
        --algo) j=$((i + 1)); algo="${!j:-}" ;;
        --algo=*) algo="${!i#--algo=}" ;;
        -conf | -conf=* | --conf*) conf=given ;;  # argparse also accepts a prefix of --conf-file
      esac
    done
    if [ -z "$conf" ] && [ -f "benchmarks/rl_zoo/$algo.yml" ]; then
      set -- "$@" --conf-file "benchmarks/rl_zoo/$algo.yml"
    fi
  fi
  exec "$ZOO_VENV/bin/rl_zoo3" "$@"
fi
ensure_venv "$VENV" pyproject.toml constraints.txt -- -c constraints.txt -e '.[test]'
case "$cmd" in
  test) exec "$VENV/bin/python" -m pytest "$@" ;;
  lint) exec "$VENV/bin/ruff" check "${@:-.}" ;;
  leaderboard) exec "$VENV/bin/python" -m benchmarks.cli leaderboard "$@" ;;
  bench) name="$1"; shift; exec "$VENV/bin/python" -m "benchmarks.$name" "$@" ;;
  bench-cli) exec "$VENV/bin/python" -m benchmarks.cli "$@" ;;
  python) exec "$VENV/bin/python" "$@" ;;
  *) echo "usage: ./run.sh {leaderboard|test|lint|bench NAME|bench-cli ARGS|python ARGS|zoo RL_ZOO3_ARGS}" >&2; exit 2 ;;
esac
