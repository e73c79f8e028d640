"""The compiled kernels against the torch reference (nurbs_env.kernels), the switch, the cache folder,
threads, and the package without numba."""

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

from nurbs_env import kernels
from nurbs_env.problem import PathProblem
from nurbs_env.robots import kr15

needs_numba = pytest.mark.skipif(not kernels.available(), reason="numba is not installed")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def robot():
    return kr15()


@needs_numba
def test_switch_follows_dtype_device_grad_and_the_context():
    x = torch.zeros(3, dtype=torch.float64)
    assert kernels.use_kernels(x)
    assert not kernels.use_kernels(x.float())
    assert not kernels.use_kernels(x.clone().requires_grad_())
    with kernels.enabled(False):
        assert not kernels.use_kernels(x)
        with kernels.enabled(True):
            assert kernels.use_kernels(x)
    assert kernels.use_kernels(x)


@needs_numba
def test_frames_flange_and_jacobian_equal_the_robot(robot):
    from nurbs_env.kernels.forward_kinematics import arm_constants, flange_pose, frames, jacobian

    rot, trans, flange = arm_constants(robot)
    q = torch.rand(50, robot.dof, dtype=torch.float64, generator=torch.Generator().manual_seed(0)) * 6 - 3
    T_ref = robot.fk(q).numpy()
    origins_ref = robot.joint_origins(q).numpy()
    J_ref = robot.jacobian(q).numpy()
    dof = robot.dof
    R = np.empty((dof + 1, 3, 3))
    p = np.empty((dof + 1, 3))
    T = np.empty((4, 4))
    J = np.empty((6, dof))
    for i, qi in enumerate(q.numpy()):
        frames(rot, trans, qi, R, p)
        flange_pose(R, p, flange, T)
        jacobian(R, p, T[:3, 3].copy(), J)
        np.testing.assert_allclose(T, T_ref[i], atol=1e-13)
        np.testing.assert_allclose(p, origins_ref[i], atol=1e-13)
        np.testing.assert_allclose(J, J_ref[i], atol=1e-12)


# ------------------------------------------------------------------ the switch across threads and problems


def test_the_switch_is_local_to_each_thread():
    """A thread's ``enabled(False)`` leaves another thread (running at the same time) on the default."""
    inside, seen, done = threading.Event(), {}, threading.Event()

    def switched_off():
        with kernels.enabled(False):
            seen["off"] = kernels.is_enabled()
            inside.set()
            done.wait(10)

    def default():
        inside.wait(10)
        seen["other"] = kernels.is_enabled()
        done.set()

    threads = [threading.Thread(target=switched_off), threading.Thread(target=default)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(20)
    assert seen == {"off": False, "other": kernels.is_enabled()}


def _recording_switch(problem: PathProblem) -> list[bool]:
    """Record, at every selection of the problem's backend, whether it is the compiled one."""
    seen: list[bool] = []
    select = problem.backend

    def recorded(*tensors):
        backend = select(*tensors)
        seen.append(backend.name == "compiled")
        return backend

    problem.backend = recorded  # an instance attribute shadows the method
    return seen


def test_problem_option_sets_the_switch_for_its_calls():
    w = np.random.default_rng(0).uniform(1, 10, (2, 16))
    free = PathProblem("paper-free")
    torch_only = PathProblem("paper-free", kernels=False)
    forced = PathProblem("paper-free", kernels=True)
    seen = {name: _recording_switch(p) for name, p in (("default", free), ("off", torch_only), ("on", forced))}
    with kernels.enabled(False):
        forced.evaluate(w)
        free.evaluate(w)
    torch_only.evaluate(w)
    assert seen == {"default": [False], "off": [False], "on": [True]}
    ref = free.evaluate(w)
    for p in (torch_only, forced):
        out = p.evaluate(w)
        # the compiled joint path agrees with torch's to the closed form's resolution near the wrist pole
        # (joints 4 and 6 to ~5e-9 rad there, tests/test_kernels_joint_path.py): costs to ~1e-10 relative
        torch.testing.assert_close(out.cost, ref.cost, rtol=1e-9, atol=0)
        assert torch.equal(out.collisions, ref.collisions)
    with pytest.raises(ValueError, match="kernels must be None, True or False; got 'yes'"):
        PathProblem("paper-free", kernels="yes")


@pytest.mark.parametrize("scenario", ["paper-free", "paper-obstacle"])
def test_two_threads_evaluating_at_once_get_the_sequential_results(scenario):
    """Study executors and vector envs may call ``evaluate`` from several threads: with the kernels on,
    each thread's results equal those of the same calls made one after the other."""
    problem = PathProblem(scenario)
    rng = np.random.default_rng(1)
    batches = [rng.uniform(1, 10, (b, 16)) for b in (1, 20, 7, 20, 1, 33)]
    expected = [problem.evaluate(w) for w in batches]
    results: dict[int, list] = {}
    start = threading.Barrier(2)

    def worker(k: int) -> None:
        start.wait(10)
        results[k] = [problem.evaluate(w) for w in (batches if k == 0 else batches[::-1])]

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(300)
    assert sorted(results) == [0, 1]
    for got, ref in zip(results[0] + results[1][::-1], expected + expected):
        assert torch.equal(got.cost, ref.cost) and torch.equal(got.collisions, ref.collisions)
        assert torch.equal(got.ik_converged, ref.ik_converged) and torch.equal(got.clearance, ref.clearance)


@needs_numba
def test_parallel_kernels_run_from_two_threads_at_once():
    """numba's threading layer takes concurrent ``prange`` launches (omp, tbb), or the kernels stay in
    the main thread (workqueue)."""
    import numba

    @numba.njit(parallel=True)
    def row_sums(x, out):  # (B, n) -> (B,)
        for b in numba.prange(x.shape[0]):
            s = 0.0
            for i in range(x.shape[1]):
                s += x[b, i] * x[b, i]
            out[b] = s

    x = np.random.default_rng(2).random((4000, 50))
    ref = (x * x).sum(1)
    kernels.match_torch_threads()
    row_sums(x, np.empty(len(x)))  # compile in this thread
    layer = kernels.threading_layer()
    assert layer in ("omp", "tbb", "workqueue")
    errors: list[str] = []
    in_worker: list[bool] = []

    def worker() -> None:
        in_worker.append(kernels.use_kernels(torch.zeros(1, dtype=torch.float64)))
        if layer == "workqueue":
            return
        for _ in range(50):
            out = np.empty(len(x))
            row_sums(x, out)
            if not np.allclose(out, ref, rtol=1e-14):
                errors.append("wrong sums")

    threads = [threading.Thread(target=worker) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert errors == []
    assert in_worker == [kernels.is_enabled() and layer != "workqueue"] * 2


# ------------------------------------------------------------------ where the compiled code is cached


@needs_numba
def test_cache_folder_falls_back_to_a_private_one(monkeypatch, tmp_path):
    import numba

    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    assert kernels.cache_dir() == kernels._IN_TREE  # this checkout is writable
    fallback = str(tmp_path / "tmp")
    monkeypatch.setattr(kernels.tempfile, "gettempdir", lambda: fallback)
    writable = kernels._writable
    read_only = lambda folder: folder.startswith(fallback) and writable(folder)  # noqa: E731 - not the package, ~/.cache
    monkeypatch.setattr(kernels, "_writable", read_only)
    folder = kernels.cache_dir()
    assert folder.startswith(fallback) and os.stat(folder).st_mode & 0o777 == 0o700  # made private
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "mine"))
    assert kernels.cache_dir() == str(tmp_path / "mine")  # NUMBA_CACHE_DIR wins


@needs_numba
@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX owners and modes")
@pytest.mark.parametrize("shared_by", ["tmpdir", "NUMBA_CACHE_DIR"])
def test_a_cache_folder_others_can_write_is_refused_and_what_was_planted_never_loads(tmp_path, shared_by):
    """Another user pre-creates the temporary-directory fallback (or the folder NUMBA_CACHE_DIR names)
    world-writable and plants a numba index there whose unpickling would create a marker file: the folder is
    refused with a warning, the kernel compiles elsewhere and the marker never appears."""
    not_a_dir = tmp_path / "a-file"
    not_a_dir.write_text("")  # the package's __pycache__ and ~/.cache/numba under it: neither can be made
    tmp = tmp_path / "tmp"
    fallback = tmp / f"nurbs-env-numba-{os.getuid()}" if shared_by == "tmpdir" else tmp_path / "shared-cache"
    fallback.mkdir(parents=True)
    fallback.chmod(0o777)
    marker = tmp_path / "planted-code-ran"
    code = r"""
import os, pickle, sys, warnings
warnings.simplefilter("always")
from nurbs_env import kernels
kernels._IN_TREE = os.path.join(sys.argv[1], "__pycache__")
assert kernels.available()  # what the package asks before it imports a kernel module
from numba.core.caching import _CacheLocator
from nurbs_env.kernels import curve_points
fn = curve_points.knot_span
sub = os.path.join(sys.argv[2], _CacheLocator.get_suitable_cache_subpath(curve_points.__file__))
os.makedirs(sub, exist_ok=True)
name = "curve_points.knot_span-%d.py%d%d%s.nbi" % (fn.py_func.__code__.co_firstlineno, sys.version_info[0],
                                                  sys.version_info[1], getattr(sys, "abiflags", ""))
class Plant:
    def __reduce__(self):
        return (open, (sys.argv[3], "w"))
with open(os.path.join(sub, name), "wb") as f:
    pickle.dump(Plant(), f)
import numpy as np
print("SPAN", fn(np.array([0., 0., 0., 0., 1., 1., 1., 1.]), 0.5, 3, 4))
print("CACHE", kernels.cache_dir(), oct(os.stat(kernels.cache_dir()).st_mode & 0o777))
"""
    env = {**os.environ, "TMPDIR": str(tmp), "XDG_CACHE_HOME": str(not_a_dir),
           "NUMBA_CACHE_DIR": str(fallback) if shared_by == "NUMBA_CACHE_DIR" else ""}
    done = subprocess.run([sys.executable, "-c", code, str(not_a_dir), str(fallback), str(marker)],
                          capture_output=True, text=True, env=env, timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert not marker.exists()  # the planted index was never unpickled
    assert "SPAN 3" in done.stdout
    assert "is writable by group or others (mode 0o777); not used" in done.stderr
    cache, mode = done.stdout.split("CACHE ")[1].split()
    assert os.path.isabs(cache) and not Path(cache).is_relative_to(fallback) and mode == "0o700"
    assert not os.path.exists(cache)  # this process's own folder, removed at its exit


@needs_numba
def test_an_empty_or_relative_xdg_cache_home_gives_no_relative_cache_folder(monkeypatch):
    home = os.path.expanduser("~")
    for value in ("", "relative/cache"):
        monkeypatch.setenv("XDG_CACHE_HOME", value)
        folder = kernels._user_wide()
        assert folder is not None and os.path.isabs(folder)
        if os.name == "posix" and sys.platform != "darwin":
            assert folder == os.path.join(home, ".cache", "numba")


@needs_numba
@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX owners and modes")
def test_a_shared_numba_cache_dir_is_refused_with_a_warning(monkeypatch, tmp_path):
    import numba

    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    monkeypatch.setattr(kernels, "_private_tmp", [])
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(shared))
    with pytest.warns(RuntimeWarning, match=r"is writable by group or others \(mode 0o777\); not used"):
        folder = kernels.cache_dir()
    assert folder == kernels._private_tmp[0] and os.stat(folder).st_mode & 0o777 == 0o700
    assert not folder.startswith(str(shared)) and not any(shared.iterdir())
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "mine"))
    assert kernels.cache_dir() == str(tmp_path / "mine")  # a private NUMBA_CACHE_DIR is used (made 0700)
    assert os.stat(tmp_path / "mine").st_mode & 0o777 == 0o700


# ------------------------------------------------------------------ without numba


NO_NUMBA = r"""
import json, sys
sys.modules["numba"] = None  # "import numba" now raises ImportError, as where numba is not installed
import numpy as np
from nurbs_env import kernels
from nurbs_env.problem import PathProblem
w = np.random.default_rng(3).uniform(1, 10, (3, 16))
out = {"available": kernels.available(), "use": kernels.use_kernels()}
for name in ("paper-free", "paper-obstacle"):
    r = PathProblem(name).evaluate(w)
    out[name] = [r.cost.tolist(), r.collisions.tolist()]
out["numba"] = [m for m in sys.modules if m.startswith("numba.")]
print(json.dumps(out))
"""


def test_the_package_imports_and_evaluates_without_numba():
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", NO_NUMBA], capture_output=True, text=True, env=env, timeout=300,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["available"] is False and out["use"] is False and out["numba"] == []
    w = np.random.default_rng(3).uniform(1, 10, (3, 16))
    with kernels.enabled(False):
        for name in ("paper-free", "paper-obstacle"):
            ref = PathProblem(name).evaluate(w)
            np.testing.assert_allclose(out[name][0], ref.cost.numpy(), rtol=1e-9, atol=0)  # kernels on in this process
            assert out[name][1] == ref.collisions.tolist()


# ------------------------------------------------------------------ the speed law and the path lengths


def _scenario_problems():
    from nurbs_env.scenarios import random_scenario

    robot = kr15()
    yield "paper-free", PathProblem("paper-free")
    yield "paper-obstacle", PathProblem("paper-obstacle")
    for seed in (4, 9):
        yield f"random-{seed}", PathProblem(random_scenario(np.random.default_rng(seed), robot), robot=robot)


@needs_numba
@pytest.mark.usefixtures("one_torch_thread")
def test_speed_law_and_path_lengths_equal_the_torch_path():
    """Kernels on against ``enabled(False)``: f_t, f_q, f_dis to 1e-13 relative, the segment durations (and the
    times of ``details=True``) bit-equal, on the paper's scenarios and random ones."""
    rng = np.random.default_rng(5)
    for name, problem in _scenario_problems():
        for batch in (1, 12):
            w = torch.as_tensor(rng.uniform(1, 10, (batch, 16)))
            with kernels.enabled(False):  # one joint path for both sides (the joint-path kernel is tested apart)
                jp, _ = problem.joint_path(w, problem.curve(w))
                collisions = torch.zeros(batch, dtype=torch.int64)
                ref_timing = problem.timing(jp)
                ref = problem.cost_terms(jp, ref_timing, collisions)
                ref_times = ref_timing.details(problem.robot)["times"]
            timing = problem.timing(jp)
            ours = problem.cost_terms(jp, timing, collisions)
            for key in ("time", "joint_distance", "cartesian_distance"):
                torch.testing.assert_close(ours[key], ref[key], rtol=1e-13, atol=0, msg=f"{name} {key}")
            assert torch.equal(timing.details(problem.robot)["times"], ref_times), name


@needs_numba
def test_kernels_leave_torch_thread_count_alone():
    """numba's omp layer shares torch's OpenMP runtime and resets its thread count when its pool starts:
    ``kernels`` puts it back, so ``torch.set_num_threads(1)`` holds after the first kernel."""
    code = ("import torch; torch.set_num_threads(1)\n"
            "from nurbs_env import kernels\n"
            "kernels.match_torch_threads(1000); kernels.threading_layer()\n"
            "print(torch.get_num_threads())")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-1] == "1"


@needs_numba
def test_segment_kernels_equal_the_torch_functions_on_several_threads():
    """The kernels alone, on padded random joint paths, above :data:`kernels.PARALLEL_MIN_ITEMS` (two threads)
    and below it (one)."""
    from nurbs_env import cost
    from nurbs_env.kernels.segment_costs import path_lengths, speed_timing
    from nurbs_env.path import segment_durations

    g = torch.Generator().manual_seed(6)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        for batch in (kernels.PARALLEL_MIN_ITEMS + 6, 3):
            joints = torch.cumsum(0.1 * torch.randn(batch, 150, 6, generator=g, dtype=torch.float64), 1)
            joints[:, 120:] = joints[:, 119:120]  # rows padded with their last point
            positions = torch.randn(batch, 150, 3, generator=g, dtype=torch.float64)
            limits = torch.tensor([2.7, 2.7, 2.7, 6.0, 5.5, 9.0], dtype=torch.float64)
            durations, total = speed_timing(joints, limits)
            assert torch.equal(durations, segment_durations(joints, limits))
            torch.testing.assert_close(total, durations.sum(1), rtol=1e-14, atol=0)
            f_q, f_dis = path_lengths(joints, positions)
            torch.testing.assert_close(f_q, cost.joint_distance(joints), rtol=1e-14, atol=0)
            torch.testing.assert_close(f_dis, cost.cartesian_distance(positions), rtol=1e-14, atol=0)
    finally:
        torch.set_num_threads(threads)


def test_the_compiled_code_is_keyed_on_every_kernel_source(tmp_path):
    """A change to any kernel module (not only the one a function is in) moves the cache folder."""
    import shutil

    here = Path(kernels.__file__).parent
    copy = tmp_path / "kernels"
    copy.mkdir()
    for source in here.glob("*.py"):
        shutil.copy(source, copy / source.name)
    assert kernels.sources_hash(str(copy)) == kernels.sources_hash()
    with open(copy / "curve_points.py", "a") as f:
        f.write("\n# a changed helper\n")
    assert kernels.sources_hash(str(copy)) != kernels.sources_hash()
    if kernels.available():
        assert Path(kernels.compiled_code_dir()).name == f"kernels-{kernels.sources_hash()}"


def test_a_first_compilation_is_announced_in_one_line(tmp_path):
    """An empty cache: one line on stderr says that the kernels compile; a second process says nothing."""
    pytest.importorskip("numba")
    code = ("import numpy as np; from nurbs_env import PathProblem; from nurbs_env.kernels import curve_points; "
            "curve_points.knot_span(np.linspace(0, 1, 9), 0.5, 2, 6)")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    (tmp_path / "cache").mkdir(mode=0o700)
    first = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-2000:]
    notices = [line for line in first.stderr.splitlines() if "compiling the CPU kernels" in line]
    assert len(notices) == 1 and "once per install" in notices[0]
    again = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "compiling" not in again.stderr


def test_precompile_prunes_earlier_kernel_versions(tmp_path):
    """In the package's own cache every other kernel version goes; in a shared one only those unused for
    STALE_DAYS days; the current folder, links and other names stay."""
    import os

    from nurbs_env.precompile import STALE_DAYS, prune

    now = 1.0e9
    base = tmp_path / "cache"
    current, fresh, stale = (base / f"kernels-{name}" for name in ("cur", "fresh", "stale"))
    for folder in (current, fresh, stale):
        folder.mkdir(parents=True)
        (folder / "index.nbi").write_bytes(b"x")
    old = now - (STALE_DAYS + 1) * 86400.0
    for path in (stale, stale / "index.nbi"):
        os.utime(path, (old, old))
    for path in (fresh, fresh / "index.nbi", current, current / "index.nbi"):
        os.utime(path, (now - 86400.0, now - 86400.0))
    (base / "other").mkdir()
    outside = tmp_path / "outside"
    outside.mkdir()
    (base / "kernels-link").symlink_to(outside, target_is_directory=True)

    assert prune(str(base), str(current), own=False, now=now) == [str(stale)]
    assert fresh.is_dir() and current.is_dir() and not stale.exists()
    assert prune(str(base), str(current), own=True, now=now) == [str(fresh)]
    assert sorted(p.name for p in base.iterdir()) == ["kernels-cur", "kernels-link", "other"]
    assert outside.is_dir()


def _leaf(x, out, i):  # a per-point function of a scratch kernel's kind: too large for LLVM to inline
    acc = 0.0
    for j in range(x.shape[0]):
        for k in range(x.shape[0]):
            acc += np.arctan2(x[j], x[k] + 1.0) * np.cos(x[k]) / (1.0 + np.sqrt(abs(x[j] * x[k])))
    for j in range(x.shape[0]):
        acc = np.sin(acc + x[j]) * np.exp(-abs(acc))
    out[i] = acc


def _rows(x, out):  # its caller's loop, handing a view per point
    for i in range(x.shape[0]):
        _leaf(x[i], out, i)


def _preset_options(preset) -> dict:
    """A preset's numba options (compiled here without the disk cache)."""
    def probe(x):
        return x

    options = dict(preset(probe).targetoptions)
    for implied in ("cache", "nopython"):  # (njit's own)
        options.pop(implied, None)
    return options


@needs_numba
def test_the_scratch_preset_keeps_no_reference_counts_in_the_loop():
    """Why the scratch kernels carry numba's private ``_nrt=False`` (nurbs_env.kernels._presets.scratch_kernel):
    with the runtime on, the caller counts a reference to every view it hands to a function in its loop (calls
    to NRT_incref / NRT_decref, atomic operations, in the loop's block with the call); the preset's compiled code
    has none. (Timed: the joint-path stage takes 7-13 % more CPU time without the flag.)"""
    import re

    from numba import njit

    from nurbs_env.kernels import _presets

    scratch = _presets.scratch_kernel
    assert _preset_options(scratch).get("_nrt") is False
    assert all("_nrt" not in _preset_options(p) for p in (_presets.helper, _presets.row_kernel,
                                                           _presets.batch_kernel))
    x, out = np.random.default_rng(0).uniform(-1, 1, (7, 6)), np.empty(7)
    counts = {}
    for name, options in (("runtime", _preset_options(_presets.row_kernel)), ("scratch", _preset_options(scratch))):
        leaf = njit(**options)(_leaf)
        rows = njit(**options)(type(_rows)(_rows.__code__, {**_rows.__globals__, "_leaf": leaf}))
        rows(x, out)
        want = np.empty(7)
        for i in range(7):
            _leaf(x[i], want, i)
        np.testing.assert_allclose(out, want, rtol=1e-12)
        ir = next(iter(rows.inspect_llvm().values()))
        body = re.search(r"define [^\n]*5_rows[^\n]*\{.*?\n\}", ir, re.S).group(0)
        blocks = re.split(r"\n(?=[A-Za-z_.0-9]+:)", body)
        call = [b for b in blocks if "5_leaf" in b and not b.startswith("define")]
        assert len(call) == 1, name  # the loop's block that calls the leaf
        counts[name] = (body.count("NRT_incref") + body.count("NRT_decref"), call[0].count("NRT_"))
    assert counts["runtime"][1] > 0 and counts["scratch"] == (0, 0), counts


@needs_numba
def test_a_parallel_loop_drops_stores_into_named_tuple_fields():
    """Why the batch kernels take the fields they write into local names before their ``prange`` loop
    (tests/test_kernel_sources.py holds them to it): numba's parallel loop silently drops a store into a field
    of a named tuple it captures, while the same store through a local name, or inside a called function, lands.
    Should numba fix it, this test fails and the rule may go."""
    from typing import NamedTuple

    from numba import njit, prange

    class Pair(NamedTuple):
        a: np.ndarray
        b: np.ndarray

    @njit(parallel=True)
    def through_field(p):
        for i in prange(p.a.shape[0]):
            p.a[i] = p.b[i] + 1.0

    @njit(parallel=True)
    def through_local(p):
        a = p.a
        for i in prange(a.shape[0]):
            a[i] = p.b[i] + 1.0

    for kernel, want in ((through_field, 0.0), (through_local, 2.0)):
        pair = Pair(np.zeros(8), np.ones(8))
        kernel(pair)
        assert (pair.a == want).all(), kernel.__name__
