"""Every command-line entry point prints its help and exits 0 (argparse formats help strings with
``%``, so a literal percent sign in one crashes ``--help`` only when it is asked for)."""
from __future__ import annotations

import importlib

import pytest

MODULES = ["cli", "env_speed", "figures", "learning_curves", "planner_speed", "svm_dataset", "table1", "train"]


@pytest.mark.parametrize("argv", [["--help"], ["leaderboard", "--help"], ["ci", "--help"]], ids=" ".join)
def test_leaderboard_cli_help(argv, capsys):
    from benchmarks import cli

    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == 0
    assert "usage:" in capsys.readouterr().out


@pytest.mark.parametrize("module", MODULES)
def test_benchmark_module_help(module, capsys):
    main = importlib.import_module(f"benchmarks.{module}").main
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    assert "usage:" in capsys.readouterr().out
