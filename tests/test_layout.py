"""The package's layout: no import cycle between its modules, and no name that a package
exports over one of its own submodules."""

from __future__ import annotations

import ast
import importlib
import pkgutil
from pathlib import Path

import wam_mic

ROOT = Path(wam_mic.__file__).parent


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, modules: set[str]) -> set[str]:
    """The wam_mic modules ``path`` imports anywhere (top level, functions, TYPE_CHECKING),
    each as the module named, or the package's submodule for ``from package import name``."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names if alias.name in modules}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                if sub in modules:
                    found.add(sub)
                elif node.module in modules:
                    found.add(node.module)
    return found


def _graph() -> dict[str, set[str]]:
    paths = {_module_name(p): p for p in ROOT.rglob("*.py")}
    modules = set(paths)
    return {name: _imports(path, modules) - {name} for name, path in paths.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return components


def _without_packages(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The graph with each package's ``__init__`` merged away: an import of a package counts
    as an import of nothing, so that a re-exporting ``__init__`` is not itself a cycle."""
    packages = {name for name in graph if (ROOT.parent / name.replace(".", "/")).is_dir()}
    return {name: targets - packages for name, targets in graph.items() if name not in packages}


def test_a_cycle_is_found_where_there_is_one():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_module_of_wam_mic_imports_one_that_imports_it_back():
    assert _cycles(_without_packages(_graph())) == []


def test_no_package_exports_a_name_over_its_own_submodule():
    shadowed = []
    for info in pkgutil.walk_packages(wam_mic.__path__, "wam_mic."):
        if info.name.endswith("__main__"):
            continue
        module = importlib.import_module(info.name)
        package_name, _, short = info.name.rpartition(".")
        package = importlib.import_module(package_name)
        if getattr(package, short, module) is not module:
            shadowed.append(info.name)
    assert shadowed == []


def test_the_run_module_and_the_run_function_are_each_reachable_by_name():
    import wam_mic.experiments.runner as runner
    from wam_mic.experiments import run

    assert run is runner.run
    assert callable(run) and runner.__name__ == "wam_mic.experiments.runner"


def test_import_wam_mic_loads_none_of_the_heavy_libraries_until_a_name_is_used():
    """``import wam_mic`` (and so ``python -m wam_mic.cli``'s first import) loads the error
    types alone: no NumPy, SciPy, numba, scikit-learn, MuJoCo or Pinocchio. Each public name
    is then the object its own package exports."""
    import subprocess
    import sys

    heavy = ("numpy", "scipy", "numba", "sklearn", "mujoco", "pinocchio", "dm_control")
    code = (
        "import sys, wam_mic; "
        f"loaded = [m for m in {heavy!r} if m in sys.modules]; "
        "assert not loaded, loaded; "
        "assert wam_mic.InputError.__module__ == 'wam_mic.errors'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    homes = {"wam_mic.gains", "wam_mic.learning", "wam_mic.policy", "wam_mic.errors"}
    for name in wam_mic.__all__:
        value = getattr(wam_mic, name)
        assert any(getattr(importlib.import_module(h), name, None) is value for h in homes), name
    assert set(wam_mic.__all__) <= set(dir(wam_mic))
    try:
        wam_mic.no_such_name  # noqa: B018
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:
        raise AssertionError("wam_mic.no_such_name did not raise AttributeError")


def test_bad_input_and_listing_load_neither_the_simulation_nor_the_review():
    """``wam-mic run`` checks the scenario and its options, and ``wam-mic list`` reads the
    scenarios, before anything heavy is imported: the scenario's tables are the parameter
    classes (:mod:`wam_mic.policy.parameters`, :mod:`wam_mic.learning.hyperparameters`), not
    the learners, so no numba kernel, SciPy solver, MuJoCo, Pinocchio, matplotlib or Rerun
    loads for a one-line error."""
    import subprocess
    import sys

    heavy = ("scipy", "numba", "sklearn", "mujoco", "pinocchio", "matplotlib", "rerun")
    code = (
        "import contextlib, io, sys\n"
        "from wam_mic.cli import main\n"
        "with contextlib.redirect_stderr(io.StringIO()) as err:\n"
        "    codes = [main(['run', 'no_such_scenario']),\n"
        "             main(['run', 'transport', '--rate', '1e9']),\n"
        "             main(['sweep', 'frontier', '--workers', '0'])]\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    codes.append(main(['list']))\n"
        "assert codes == [2, 2, 2, 0], (codes, err.getvalue())\n"
        f"loaded = [m for m in {heavy!r} if m in sys.modules]\n"
        "assert not loaded, loaded\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
