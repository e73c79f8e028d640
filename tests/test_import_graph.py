"""The module import graph of ``nurbs_env`` and ``optimizers`` (read with ``ast``, imports inside
functions included) has no cycle, and no two modules share a name; ``import nurbs_env`` is cheap.

An edge is an import written in a file: ``from .a import b`` points at the module ``a.b`` when
there is one, else at ``a``. The parent packages Python also loads on the way are not edges (each
``__init__`` has its own). Imports under ``if TYPE_CHECKING:`` or ``if __name__ == "__main__":``
never run on import and are left out; in a module that calls ``importlib.import_module``, a dotted
string naming a module is an edge (lazy tables).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("nurbs_env", "optimizers")


def _modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the packages (a package is its ``__init__``)."""
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _not_run_on_import(tree: ast.AST) -> set[int]:
    """ids of the nodes under ``if TYPE_CHECKING:`` or ``if __name__ == "__main__":`` (never run when
    the module is imported)."""
    skipped = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and any(k in ast.unparse(node.test) for k in ("TYPE_CHECKING", "__main__")):
            skipped |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return skipped


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The modules of ``modules`` that ``name`` imports anywhere in its file."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    skipped = _not_run_on_import(tree)
    found = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([node.module] if node.module else []))
            for alias in node.names:
                found.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base)
    if "import_module" in path.read_text():  # lazy tables: "package.module" or "package.module:attribute"
        found |= {node.value.split(":")[0] for node in ast.walk(tree)
                  if isinstance(node, ast.Constant) and isinstance(node.value, str) and "." in node.value}
    return {m for m in found if m in modules and m != name}


def import_graph() -> dict[str, set[str]]:
    """module -> the modules it imports (within the packages)."""
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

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
                out.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_graph_is_read_right():
    graph = import_graph()
    assert "nurbs_env.envs" in graph["nurbs_env"]  # a module-level import
    assert "nurbs_env.problem" in graph["nurbs_env"]  # a lazy table read by importlib
    assert "nurbs_env.robots.dynamics" in graph["nurbs_env.robots.robot"]  # an import inside a method
    assert "nurbs_env.benchmarks" in graph["nurbs_env.cli"]  # an import inside a function
    assert "optimizers.paper" in graph["optimizers.pso"]  # a relative import
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    assert cycles(import_graph()) == []


def test_optimizers_import_nothing_of_nurbs_env():
    graph = import_graph()
    assert {m: sorted(d) for m, d in graph.items() if m.startswith("optimizers")
            and any(x.startswith("nurbs_env") for x in d)} == {}


#: thin aliases kept for old command lines (``python -m nurbs_env.bench``), allowed a shared name
ALIASES = {"nurbs_env.bench"}


def test_no_two_modules_share_a_name():
    leaves = Counter(name.rpartition(".")[2].lstrip("_") for name in _modules() if name not in ALIASES
                     and name not in PACKAGES and not name.endswith("__main__"))
    assert [name for name, count in leaves.items() if count > 1] == []


def test_import_nurbs_env_registers_the_ids_without_torch_and_loads_the_rest_on_access():
    code = """
import sys
import gymnasium as gym
import nurbs_env
from nurbs_env.envs import ENV_IDS
assert all(i in gym.registry for i in ENV_IDS), "ids not registered"
assert "torch" not in sys.modules and "nurbs_env.problem" not in sys.modules, "eager import"
from nurbs_env import PathProblem, robots
assert PathProblem.__module__ == "nurbs_env.problem" and nurbs_env.PathResult.__name__ == "PathResult"
assert robots.kr15 is nurbs_env.robots.kr15 and "torch" in sys.modules
print("ok")
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
