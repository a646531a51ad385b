"""Code fingerprints of the leaderboard cache, derived from what the code actually imports.

:func:`imported_files` follows the ``import`` statements (module level and inside functions, read
with :mod:`ast`, nothing is executed) of root modules through the packages of this distribution
(:data:`DISTRIBUTION_PACKAGES`), and returns their files plus the data files of every package
reached (e.g. the selector model in ``planners/data``). :func:`third_party_distributions` maps the
other top-level imports of those files to installed distributions, with their requirements.
:func:`files_fingerprint` hashes names and bytes of files plus key/value pairs (the versions).
"""

from __future__ import annotations

import ast
import functools
import hashlib
import re
import sys
from collections.abc import Iterable
from importlib import metadata as importlib_metadata
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
DISTRIBUTION_PACKAGES = ("overtake_env", "planners", "benchmarks")
"""Top-level packages of this distribution: the imports :func:`imported_files` follows."""
NOT_FOLLOWED = frozenset({"benchmarks.policies"})
"""Modules whose own file is hashed but whose imports are not followed: the policy registry imports
every policy lazily, and each policy's rows should depend on its own code only."""

__all__ = [
    "DISTRIBUTION_PACKAGES",
    "distribution_versions",
    "files_fingerprint",
    "imported_files",
    "imported_modules",
    "third_party_distributions",
]


def module_file(name: str, root: Path = REPO_ROOT) -> Path | None:
    """The source file of module ``name`` of this distribution (a package's ``__init__.py``), or None."""
    base = Path(root, *name.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _import_nodes(tree: ast.Module, module_level: bool) -> Iterable[ast.AST]:
    """Every node of ``tree``, or (``module_level``) those outside function bodies."""
    if not module_level:
        return ast.walk(tree)
    nodes, todo = [], list(tree.body)
    while todo:
        node = todo.pop()
        nodes.append(node)
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            todo.extend(ast.iter_child_nodes(node))
    return nodes


def _imports(path: Path, name: str, module_level: bool = False) -> set[str]:
    """:func:`_parsed_imports`, cached while the file is unchanged."""
    stat = path.stat()
    return _parsed_imports(path, name, module_level, stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=4096)
def _parsed_imports(path: Path, name: str, module_level: bool, mtime_ns: int, size: int) -> frozenset[str]:
    """Absolute names the import statements of a module's source name (``from a import b`` gives
    ``a`` and ``a.b``, which is a module when ``b`` is a submodule); ``module_level``: only the
    imports that run when the module is imported (not those inside functions)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in _import_nodes(ast.parse(path.read_text(), filename=str(path)), module_level):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            parts = package.split(".") if package else []
            base_parts = parts[: len(parts) - node.level + 1] if node.level else []
            base = ".".join([*base_parts, *([node.module] if node.module else [])])
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names if alias.name != "*")
    return frozenset(n for n in found if n)


def _module_name(path: Path, root_dir: Path) -> str:
    """The dotted module name of a source file below ``root_dir`` ("" outside it)."""
    if not path.is_relative_to(root_dir):
        return ""
    parts = path.relative_to(root_dir).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


@functools.cache
def _closure(roots: tuple[str, ...], root_dir: Path) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(modules of this distribution reached, other top-level names imported), both sorted."""
    seen: set[str] = set()
    external: set[str] = set()
    todo = list(roots)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        if name.split(".")[0] not in DISTRIBUTION_PACKAGES:
            external.add(name.split(".")[0])
            continue
        path = module_file(name, root_dir)
        if path is None:
            continue  # an attribute imported from a module (``from a import f``), not a module
        seen.add(name)
        todo.extend(p for p in _parents(name) if p not in seen)  # importing a.b runs a/__init__.py
        if name not in NOT_FOLLOWED:
            todo.extend(_imports(path, name))
    return tuple(sorted(seen)), tuple(sorted(external))


def imported_modules(roots: Iterable[str], root_dir: Path = REPO_ROOT) -> list[str]:
    """The modules of this distribution that ``roots`` import transitively (the roots included)."""
    return list(_closure(tuple(sorted(roots)), Path(root_dir))[0])


DATA_FOLDER = "data"
"""A package's data files (models the code loads) live in its ``data/`` folder."""


def _package_data(package_dir: Path) -> list[Path]:
    """The files below a package's :data:`DATA_FOLDER` (hidden ones and caches excluded)."""
    folder = package_dir / DATA_FOLDER
    if not folder.is_dir():
        return []
    return [p for p in sorted(folder.rglob("*")) if p.is_file() and "__pycache__" not in p.parts
            and not p.name.startswith(".")]


def imported_files(roots: Iterable[str], root_dir: Path = REPO_ROOT) -> list[Path]:
    """The source files of :func:`imported_modules` plus the data files of every package among them."""
    root_dir = Path(root_dir)
    files: set[Path] = set()
    for name in imported_modules(roots, root_dir):
        path = module_file(name, root_dir)
        assert path is not None
        files.add(path)
        if path.name == "__init__.py":
            files.update(_package_data(path.parent))
    return sorted(files)


@functools.lru_cache(maxsize=1)
def _packages_distributions() -> dict[str, list[str]]:
    return importlib_metadata.packages_distributions()


@functools.cache
def _requirements(dist: str) -> list[str]:
    """The distributions ``dist`` requires without an extra (names normalised)."""
    try:
        requires = importlib_metadata.requires(dist) or []
    except importlib_metadata.PackageNotFoundError:
        return []
    names = []
    for req in requires:
        if re.search(r"extra\s*==", req):
            continue
        match = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", req.strip())
        if match:
            names.append(match.group(0))
    return names


def _normalise(dist: str) -> str:
    return re.sub(r"[-_.]+", "-", dist).lower()


def third_party_distributions(files: Iterable[Path], root_dir: Path = REPO_ROOT) -> list[str]:
    """Installed distributions the Python ``files`` import at module level (outside this
    distribution and the standard library; an optional backend imported inside a function, e.g.
    Ray, does not count), with everything they require: normalised names, sorted."""
    names: set[str] = set()
    for path in map(Path, files):
        if path.suffix == ".py" and path.is_file():
            name = _module_name(path, Path(root_dir))
            if name not in NOT_FOLLOWED:
                names.update(n.split(".")[0] for n in _imports(path, name, module_level=True))
    mapping = _packages_distributions()
    todo = [d for n in sorted(names - set(DISTRIBUTION_PACKAGES) - set(sys.stdlib_module_names))
            for d in mapping.get(n, [])]
    seen: set[str] = set()
    while todo:
        dist = _normalise(todo.pop())
        if dist not in seen:
            seen.add(dist)
            todo.extend(_requirements(dist))
    return sorted(seen)


@functools.cache
def _installed_version(dist: str) -> str:
    try:
        return importlib_metadata.version(dist)
    except importlib_metadata.PackageNotFoundError:
        return "not installed"


def distribution_versions(names: Iterable[str]) -> dict[str, str]:
    """Installed version of each distribution (``"not installed"`` where absent; read once per process)."""
    return {dist: _installed_version(dist) for dist in names}


def _files_below(path: Path) -> list[Path]:
    if path.is_dir():
        return sorted(p for p in path.rglob("*") if p.is_file() and p.suffix != ".pyc"
                      and not any(part == "__pycache__" or part.startswith(".") for part in p.relative_to(path).parts))
    return [path]


def files_fingerprint(paths: Iterable[str | Path], extra: dict[str, str] | None = None,
                      root: Path = REPO_ROOT) -> str:
    """12-hex-digit SHA-1 over the names and bytes of the files in ``paths``, in sorted order, plus
    the ``extra`` key/value pairs. A folder stands for every file below it except ``__pycache__``,
    ``*.pyc`` and hidden ones; a name is taken relative to ``root`` where the file is below it,
    else the bare file name (so a models folder can move); a missing path hashes as missing, so
    adding it changes the result."""
    digest = hashlib.sha1()
    files = sorted({f for p in paths for f in _files_below(Path(root) / p)})
    for f in files:
        name = f.relative_to(root).as_posix() if f.is_relative_to(root) else f.name
        digest.update(name.encode() + b"\0")
        digest.update(f.read_bytes() if f.is_file() else b"<missing>")
        digest.update(b"\0")
    for key, value in sorted((extra or {}).items()):
        digest.update(f"{key}={value}\0".encode())
    return digest.hexdigest()[:12]
