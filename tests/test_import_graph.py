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


#: The package-level layers of ARCHITECTURE.md, lowest first: a module imports only from its own layer and the
#: layers below. Where the code argues otherwise the order follows it: the kernels sit just above the robots (the
#: compiled IK returns the robots' IKResult); the scenarios sit above cost and collision (the random generator
#: checks its obstacles against the arm's capsules) and below the backend (nothing of the physics reads them: the
#: time law takes its settings as arguments).
LAYERS = (
    ("base", ("_openmp", "_private_dirs", "_safe_files", "_untrusted", "_defaults", "_interrupts", "fixed_order",
              "validation", "objective_version", "plotting")),
    ("robots", ("robots", "rotations")),
    ("kernels", ("kernels",)),
    ("nurbs", ("nurbs",)),
    ("path", ("path", "joint_path", "time_law")),
    ("cost, collision", ("cost", "collision")),
    ("scenarios", ("scenarios",)),
    ("backend", ("backend",)),
    ("problem", ("problem", "scenario_batch", "precompile")),
    ("envs", ("envs",)),
    ("integrations", ("integrations",)),
    ("study / cli / bench", ("study", "cli", "benchmarks", "bench", "")),  # "": the root package
)
#: the layers that may import the ``optimizers`` package (the study is where the two packages meet; the
#: integrations use its optional-dependency helper)
MEET_OPTIMIZERS = ("integrations", "study / cli / bench")
#: known edges against the order, each with its reason (to be moved, not to grow)
EXCEPTIONS = {
    ("nurbs_env.scenarios.reference_values", "optimizers"):
        "the reference search runs the optimizers: it belongs with the study",
}


def _layer(module: str) -> int:
    """The index in LAYERS of a nurbs_env module (by its first component below nurbs_env)."""
    top = module.split(".")[1] if "." in module else ""
    for i, (_, packages) in enumerate(LAYERS):
        if top in packages:
            return i
    raise AssertionError(f"{module} is in no layer of LAYERS: place it")


def test_every_module_has_a_layer():
    for name in import_graph():
        if name.startswith("nurbs_env"):
            _layer(name)


def test_the_layers_point_one_way():
    """Every import of a nurbs_env module goes to its own layer or a lower one (ARCHITECTURE.md's order, here
    LAYERS); the optimizers are imported only where the two packages meet."""
    bad = []
    for name, imports in import_graph().items():
        if not name.startswith("nurbs_env"):
            continue
        for target in imports:
            if (name, target.split(".")[0] if target.startswith("optimizers") else target) in EXCEPTIONS:
                continue
            if target.startswith("optimizers"):
                if LAYERS[_layer(name)][0] not in MEET_OPTIMIZERS:
                    bad.append(f"{name} -> {target} (optimizers outside {MEET_OPTIMIZERS})")
            elif target.startswith("nurbs_env") and _layer(target) > _layer(name):
                bad.append(f"{name} ({LAYERS[_layer(name)][0]}) -> {target} ({LAYERS[_layer(target)][0]})")
    assert bad == []


def test_the_order_test_can_fail():
    """The rule itself: a scenario module importing the problem, or the time law importing the scenarios, breaks it."""
    assert _layer("nurbs_env.scenarios.random") < _layer("nurbs_env.problem")
    assert _layer("nurbs_env.time_law") < _layer("nurbs_env.scenarios.scenario")
    assert _layer("nurbs_env.kernels.damped_ik") < _layer("nurbs_env.backend.compiled")
    assert _layer("nurbs_env.envs.spaces") < _layer("nurbs_env.study.runs")


def test_no_private_imports_across_packages():
    """No module imports a private module (``_name``) of another subpackage: the kernels take what they need of the
    robots from their public modules."""
    bad = [f"{name} -> {target}" for name, imports in import_graph().items() for target in imports
           if target.rpartition(".")[2].startswith("_") and target.count(".") >= 2
           and target.rpartition(".")[0] != name.rpartition(".")[0] and not name.startswith(target.rpartition(".")[0])]
    assert bad == []


def test_the_envs_action_map_is_the_optimizers_one():
    """The envs keep their own copy of ``from_unit_box`` (they do not import the optimizers): the same bits."""
    import numpy as np

    from nurbs_env.envs.spaces import from_unit_box
    from optimizers.base import from_unit_box as reference

    rng = np.random.default_rng(0)
    a = rng.uniform(-1.5, 1.5, (50, 16))
    lower, upper = np.full(16, 1.0), np.full(16, 10.0)
    assert np.array_equal(from_unit_box(a, lower, upper), reference(a, lower, upper))
    assert np.array_equal(from_unit_box(a[0].astype(np.float32), lower, upper), reference(a[0].astype(np.float32),
                                                                                       lower, upper))


def test_the_time_law_names_are_the_scenarios():
    from nurbs_env.scenarios.scenario import TIME_LAWS as scenario_laws
    from nurbs_env.time_law import TIME_LAWS

    assert TIME_LAWS == scenario_laws
