"""Tests of the code fingerprints (benchmarks.code_hash): the files come from what the code
imports, on a crafted tree of this distribution's package names."""

from __future__ import annotations

from pathlib import Path

from benchmarks import code_hash as C
from benchmarks import policies as P


def _tree(root: Path) -> None:
    files = {
        "benchmarks/__init__.py": "",
        "benchmarks/entry.py": "import numpy as np\nfrom benchmarks import helper\n\n"
                               "def lazy():\n    from planners.algo import solve\n    import ray\n    return solve\n",
        "benchmarks/helper.py": "from . import sibling\n",
        "benchmarks/sibling.py": "X = 1\n",
        "benchmarks/unused.py": "import planners.other\n",
        "benchmarks/policies.py": "def f():\n    from benchmarks import unused\n    import torch\n",
        "planners/__init__.py": "",
        "planners/algo.py": "from .maths import solve\nimport scipy\n",
        "planners/maths.py": "def solve():\n    return 0\n",
        "planners/other.py": "",
        "planners/data/model.npz": "bytes",
        "overtake_env/__init__.py": "",
    }
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)


def test_imported_files_follow_every_import_of_this_distribution(tmp_path: Path) -> None:
    _tree(tmp_path)
    modules = C.imported_modules(["benchmarks.entry"], tmp_path)
    # module-level, relative and lazy (function-level) imports are followed; unused.py is not imported
    assert modules == ["benchmarks", "benchmarks.entry", "benchmarks.helper", "benchmarks.sibling", "planners",
                       "planners.algo", "planners.maths"]
    files = {p.relative_to(tmp_path).as_posix() for p in C.imported_files(["benchmarks.entry"], tmp_path)}
    assert "planners/data/model.npz" in files and "benchmarks/unused.py" not in files  # a package's data/ folder
    # the registry's own file is hashed, its (lazy, per-policy) imports are not followed
    assert C.imported_modules(["benchmarks.policies"], tmp_path) == ["benchmarks", "benchmarks.policies"]


def test_third_party_distributions_come_from_module_level_imports(tmp_path: Path) -> None:
    _tree(tmp_path)
    dists = C.third_party_distributions(C.imported_files(["benchmarks.entry"], tmp_path), tmp_path)
    assert {"numpy", "scipy"} <= set(dists)  # scipy's requirements (numpy) are in too
    assert "ray" not in dists  # imported inside a function: an optional backend, not the code's behaviour
    assert "torch" not in C.third_party_distributions([tmp_path / "benchmarks/policies.py"], tmp_path)


def test_a_changed_imported_file_changes_the_hash_and_an_unimported_one_does_not(tmp_path: Path) -> None:
    _tree(tmp_path)

    def digest() -> str:
        return C.files_fingerprint(C.imported_files(["benchmarks.entry"], tmp_path), root=tmp_path)

    base = digest()
    (tmp_path / "benchmarks/unused.py").write_text("import planners.other  # edited\n")
    assert digest() == base
    (tmp_path / "planners/maths.py").write_text("def solve():\n    return 1\n")
    assert digest() != base


def test_registered_policies_hash_the_code_they_import() -> None:
    harness = {p.relative_to(P.REPO_ROOT).as_posix() for p in C.imported_files(P.HARNESS_MODULES)}
    assert {"benchmarks/runner.py", "benchmarks/metrics.py", "benchmarks/backends.py", "benchmarks/results_io.py",
            "benchmarks/policies.py", "overtake_env/env.py"} <= harness
    assert not any(f.startswith(("planners/", "benchmarks/baselines/")) for f in harness)
    planner = {p.relative_to(P.REPO_ROOT).as_posix() for p in P.get_policy_spec("paper").sources("overtake-v0", None)}
    assert "planners/policy.py" in planner and any(f.startswith("planners/data/") for f in planner)
