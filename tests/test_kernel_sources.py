"""The kernels' sources stay readable: arguments grouped into named structures, no positional slots in work
tuples, one decorator preset per kind of kernel, numba's private flags in the presets alone (read with ``ast``;
no numba needed)."""

import ast
from pathlib import Path

import pytest

KERNELS = Path(__file__).resolve().parents[1] / "nurbs_env" / "kernels"
PRESETS = {"helper", "row_kernel", "scratch_kernel", "batch_kernel"}
MAX_PARAMETERS = 10
NOT_KERNELS = {"__init__.py", "_presets.py", "structures.py"}  # the switch and cache, the presets, the structures


def _modules() -> dict[str, ast.Module]:
    return {p.name: ast.parse(p.read_text(), filename=str(p)) for p in sorted(KERNELS.glob("*.py"))}


def _decorator_name(node: ast.expr) -> str:
    target = node.func if isinstance(node, ast.Call) else node
    return target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")


def _kernels():
    """(module, function) of every decorated function of the kernel modules."""
    for name, tree in _modules().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef) and node.decorator_list and name not in NOT_KERNELS:
                yield name, node


def test_every_kernel_takes_at_most_ten_parameters():
    """Many arguments travel as the named tuples of nurbs_env.kernels.structures (and the modules' own)."""
    kernels = list(_kernels())
    assert len(kernels) > 80  # the walk finds the kernels (a test that sees none passes nothing)
    wide = [f"{module}:{fn.name} ({len(fn.args.args)})" for module, fn in kernels
            if len(fn.args.args) + len(fn.args.kwonlyargs) > MAX_PARAMETERS]
    assert not wide, f"kernels with more than {MAX_PARAMETERS} parameters: {wide}"


def test_every_kernel_uses_one_preset():
    """Each compiled function is declared by one decorator of nurbs_env.kernels._presets (the numba intrinsic
    aside), and numba's decorators are called nowhere else."""
    bad = []
    for module, fn in _kernels():
        names = [_decorator_name(d) for d in fn.decorator_list]
        if names == ["intrinsic"]:
            continue
        if len(names) != 1 or names[0] not in PRESETS:
            bad.append(f"{module}:{fn.name} {names}")
    assert not bad, f"kernels without exactly one preset: {bad}"
    raw = []
    for module, tree in _modules().items():
        if module == "_presets.py":
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and _decorator_name(node) in ("njit", "jit", "generated_jit", "vectorize"):
                raw.append(f"{module}:{node.lineno}")
            if isinstance(node, ast.ImportFrom) and node.module == "numba":
                raw += [f"{module}:{node.lineno} imports {a.name}" for a in node.names if a.name in ("njit", "jit")]
    assert not raw, f"numba's decorators outside the presets: {raw}"


def test_private_numba_flags_only_in_the_presets():
    """``_nrt`` and any other private (underscored) option of numba's decorators appear in _presets.py alone."""
    found = []
    for module, tree in _modules().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and _decorator_name(node) in ("njit", "jit"):
                private = [k.arg for k in node.keywords if k.arg and k.arg.startswith("_")]
                if private and module != "_presets.py":
                    found.append(f"{module}:{node.lineno} {private}")
    assert not found


@pytest.mark.parametrize("module", sorted(p.name for p in KERNELS.glob("*.py")))
def test_no_positional_slots_in_work_tuples(module):
    """No ``work[...]`` (nor a subscript of another work or settings structure: ``bw``, ``dyn``, ``arm``, ``ik``,
    ...) in a kernel source: their fields are read by name (``work.xmax``)."""
    tree = _modules()[module]
    named = {"work", "piece_work", "bw", "dyn", "arm", "ik", "path_ik", "settings", "model", "chord",
             "obstacles", "curves", "refs", "grids", "buffers", "golden", "nearest", "curve", "span", "spans"}
    bad = [f"{node.value.id}[...] at line {node.lineno}" for node in ast.walk(tree)
           if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and node.value.id in named
           and not _whole(node.slice)]
    assert not bad, bad


def _whole(index: ast.expr) -> bool:
    """``x[:]``: the whole structure as a plain tuple (how the Python-facing kernels hand it to numba)."""
    return isinstance(index, ast.Slice) and index.lower is None and index.upper is None and index.step is None


def _prange_loops(fn: ast.FunctionDef):
    for node in ast.walk(fn):
        if isinstance(node, ast.For) and isinstance(node.iter, ast.Call) and _decorator_name(node.iter) == "prange":
            yield node


def test_parallel_loops_store_into_local_arrays_only():
    """Inside a ``prange`` loop no store goes into a field of a named tuple (``out.length[b] = ...``): numba's
    parallel loop drops such a store silently (numba 0.68; tests/test_kernels.py shows it), so the batch kernels
    take the fields they write into local names before the loop."""
    bad = []
    for module, fn in _kernels():
        for loop in _prange_loops(fn):
            for node in ast.walk(loop):
                targets = node.targets if isinstance(node, ast.Assign) else (
                    [node.target] if isinstance(node, ast.AugAssign) else [])
                for t in targets:
                    for sub in ast.walk(t):
                        if isinstance(sub, ast.Subscript) and isinstance(sub.value, ast.Attribute):
                            bad.append(f"{module}:{fn.name} line {sub.lineno}")
    assert len(list(_prange_loops(next(fn for m, fn in _kernels() if fn.name == "_topp_paths")))) == 1
    assert not bad, f"stores into named-tuple fields inside prange loops: {bad}"


def test_thread_thresholds_come_from_the_one_table():
    """Every ``match_torch_threads`` call in the package names its threshold by one of nurbs_env.kernels'
    constants (MIN_ITEMS_*, PARALLEL_MIN_ITEMS) or takes the default: no number at a call site."""
    calls, literal = 0, []
    for path in sorted(KERNELS.parent.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Call) and _decorator_name(node) == "match_torch_threads":
                calls += 1
                given = node.args[1:] + [k.value for k in node.keywords if k.arg == "min_items"]
                literal += [f"{path.name}:{node.lineno}" for g in given
                            if not (isinstance(g, ast.Name) and (g.id.startswith("MIN_ITEMS_")
                                                                 or g.id == "PARALLEL_MIN_ITEMS"))]
    assert calls >= 10 and not literal, (calls, literal)


def test_kernels_called_from_python_return_no_named_tuple():
    """A compiled function that Python calls returns arrays, numbers or plain tuples, never a named tuple: numba
    boxes a named tuple by unpickling its class, Python code in which a pending Ctrl-C raises, and then calls
    the NULL it got (a segfault instead of a KeyboardInterrupt). The Python wrapper builds the named tuple."""
    compiled, called = {}, set()
    for module, tree in _modules().items():
        if module in NOT_KERNELS:
            continue
        for fn in (n for n in tree.body if isinstance(n, ast.FunctionDef)):
            if fn.decorator_list:
                compiled[fn.name] = (module, fn)
            else:  # a plain Python function of the kernel modules: what it calls is called from Python
                called |= {c.func.id for c in ast.walk(fn) if isinstance(c, ast.Call) and isinstance(c.func, ast.Name)}
    entry = [compiled[name] for name in sorted(called & set(compiled))]
    assert any(fn.name == "_track_paths" for _, fn in entry)  # the walk finds the Python-facing kernels
    bad = [f"{module}:{fn.name} line {node.lineno}" for module, fn in entry for node in ast.walk(fn)
           if isinstance(node, ast.Return) and isinstance(node.value, ast.Call)
           and isinstance(node.value.func, ast.Name) and node.value.func.id[:1].isupper()]
    assert not bad, f"kernels called from Python that return a named tuple: {bad}"


def test_clearance_per_configuration_functions_keep_no_reference_counts():
    """The arm clearance's functions run once per configuration, pair or chord point are scratch kernels (as row
    kernels, counting references to their arrays made the collision stage a quarter slower), and the path kernel
    hands them whole arrays and an index rather than a view per configuration (a view costs its caller two
    counts)."""
    functions = {n.name: n for n in ast.walk(_modules()["arm_clearance.py"]) if isinstance(n, ast.FunctionDef)}
    per_item = ["_origins", "_bounds", "_bounds_many", "_bisect_many", "_repeats", "_solve", "_samples_hit",
                "_index_ok"]
    presets = {name: _decorator_name(functions[name].decorator_list[0]) for name in per_item}
    assert presets == dict.fromkeys(per_item, "scratch_kernel")
    calls = [c for c in ast.walk(functions["_one_path"])
             if isinstance(c, ast.Call) and getattr(c.func, "id", "") in ("_origins", "_bounds", "_repeats")]
    assert len(calls) >= 5  # the walk finds the calls
    views = [f"line {c.lineno}" for c in calls if any(isinstance(a, ast.Subscript) for a in c.args)]
    assert not views, f"_one_path passes a view per configuration: {views}"
