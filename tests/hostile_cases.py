"""The hostile cases of the reliability review, re-run: one line per case, what it gives now.

Not a test module (pytest does not collect it): ``python tests/hostile_cases.py [--only SUBSTRING]`` from the
repository root prints a markdown table ``| # | kind | case | gives now |``. Everything it writes stays in a
temporary folder; a planted payload only ever touches a marker file there. Takes a few minutes (each study
case runs a tiny study); nothing needs a GPU.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TMP = Path(tempfile.mkdtemp(prefix="hostile-"))
STUDY = ["--optimizers", "random", "--scenario", "paper-free", "--seeds", "2", "--budget", "20", "--popsize", "10",
         "--set", "n_samples=30", "--workers", "1", "--no-progress"]
CASES = []


def case(kind: str, text: str):
    def register(fn):
        CASES.append((kind, text, fn))
        return fn
    return register


def cli(*args: str) -> str:
    """``nurbs-env ARGS`` in this process: ``exit N: <last stderr line>`` (a traceback named by its error)."""
    from nurbs_env import cli as c

    err, out = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = c.main(list(args))
        except SystemExit as exc:
            code = exc.code
        except BaseException as exc:  # noqa: BLE001 - a traceback is what the case reports
            return f"TRACEBACK {type(exc).__name__}: {str(exc)[:100]}"
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    return f"exit {code} in {time.perf_counter() - t0:.1f} s: {(lines[-1] if lines else '')[:150]}"


def api(fn) -> str:
    try:
        value = fn()
    except BaseException as exc:  # noqa: BLE001
        return f"{type(exc).__name__}: {str(exc).splitlines()[0][:150]}"
    return f"returns {value!r}"[:170]


def deep(depth: int = 100_000) -> str:
    return "[" * depth + "]" * depth


def forge(npz: Path) -> None:
    """Make the record of ``npz`` vouch for its current bytes (a JSON record carries no checksum of its own)."""
    import hashlib

    record = npz.with_suffix(".json")
    data = json.loads(record.read_text())
    data["arrays_sha256"] = hashlib.sha256(npz.read_bytes()).hexdigest()
    record.write_text(json.dumps(data))


def best_npz(out: Path) -> Path:
    """The arrays of the study's best run: the ones ``plot`` draws the path figures from."""
    records = [json.loads(p.read_text()) for p in (out / "runs").glob("*.json")]
    best = max(records, key=lambda r: r["best_fitness"])
    return out / "runs" / f"{best['key']}.npz"


def plot_and_read(out: Path) -> str:
    """``plot`` (a comparison draws no path figure) and the arrays read of the best run, as a reproduction's
    path figures read them (``StudyData.arrays``)."""
    from nurbs_env.study.results import StudyData

    shown = cli("plot", str(out))

    def read():
        data = StudyData.load(out)
        best = data.best_run(data.scenarios[0], data.labels[0])
        return sorted(data.arrays(best))
    return f"plot {shown[:7]}; arrays of the best run: {api(read)}"


def study(name: str) -> Path:
    out = TMP / name
    assert cli("compare", *STUDY, "--out", str(out)).startswith("exit 0"), name
    return out


# ---------------------------------------------------------------- interrupts
def _sigints(fn, n: int, spread: float) -> dict:
    outcomes: dict = {}
    rng = np.random.default_rng(0)
    for _ in range(n):
        timer = threading.Timer(float(rng.uniform(0, spread)), os.kill, (os.getpid(), signal.SIGINT))
        try:
            try:
                timer.start()
                fn()
                what = "finished"
            finally:
                timer.join()
        except KeyboardInterrupt:
            what = "KeyboardInterrupt"
        except Exception as exc:  # noqa: BLE001
            what = type(exc).__name__
        outcomes[what] = outcomes.get(what, 0) + 1
    return outcomes


@case("interrupts", "20 SIGINTs during PathProblem.evaluate (kernels included)")
def _():
    import torch

    from nurbs_env import PathProblem

    p = PathProblem("paper-obstacle")
    w = torch.full((16, 16), 5.0, dtype=torch.float64)
    p.evaluate(w)

    def loop():
        for _ in range(10_000):
            p.evaluate(w)
    return str(_sigints(loop, 20, 0.1))


@case("interrupts", "Ctrl-C (process group) during `compare --workers 1`, then rerun")
def _():
    return _ctrl_c(1)


@case("interrupts", "Ctrl-C (process group) during `compare --workers 2`, then rerun")
def _():
    return _ctrl_c(2)


def _ctrl_c(workers: int) -> str:
    out = TMP / f"ctrl-c-{workers}"
    cmd = [sys.executable, "-m", "nurbs_env.cli", "compare", *STUDY[:-3], "--workers", str(workers), "--seeds", "3",
           "--budget", "160", "--no-progress", "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    while proc.poll() is None and not list(out.glob("runs/*.json")):
        time.sleep(0.01)
    time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGINT)
    proc.communicate(timeout=60)
    failed = sum(json.loads(p.read_text())["status"] == "failed" for p in out.glob("runs/*.json"))
    rerun = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    return (f"exit {proc.returncode}, {failed} stored as failed; rerun exit {rerun.returncode}, "
            f"{rerun.stdout.splitlines()[1][:60] if len(rerun.stdout.splitlines()) > 1 else ''}")


# ---------------------------------------------------------------- caches
def _planted(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o777)
    marker = TMP / "PLANTED-RAN"
    import pickle

    class Payload:
        def __reduce__(self):
            return (Path(marker).touch, ())
    (folder / "evil.nbi").write_bytes(pickle.dumps(Payload()))
    return marker


@case("cache", "NUMBA_CACHE_DIR world-writable with a planted .nbi")
def _():
    folder = TMP / "numba-shared"
    marker = _planted(folder)
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_CACHE_DIR=str(folder))
    r = subprocess.run([sys.executable, "-c", "import nurbs_env.kernels as k; print(k.cache_dir())"], env=env,
                       capture_output=True, text=True, timeout=120)
    warning = next((ln for ln in r.stderr.splitlines() if "numba cache folder" in ln), "no warning")
    return f"cache_dir -> {r.stdout.strip()[-40:]}; {warning.split(': ', 1)[-1][:90]}; payload ran: {marker.exists()}"


@case("cache", "$TMPDIR/nurbs-env-numba-<uid> pre-made world-writable by another user")
def _():
    from nurbs_env._private_dirs import private_dir

    folder = TMP / f"nurbs-env-numba-{os.getuid()}"
    _planted(folder)
    return f"private_dir -> {private_dir(folder)!r} (refused: not used)"


@case("cache", "XDG_CACHE_HOME='' (numba would use ./numba)")
def _():
    env = dict(os.environ, PYTHONPATH=str(ROOT), XDG_CACHE_HOME="")
    r = subprocess.run([sys.executable, "-c", "import nurbs_env.kernels as k; print(k._user_wide())"], env=env,
                       capture_output=True, text=True, timeout=120, cwd=TMP)
    return f"user-wide cache -> {r.stdout.strip()!r} (absolute)"


@case("cache", "a planted file in the random-pool cache")
def _():
    import warnings

    from nurbs_env.scenarios import pool

    path = TMP / "pool.json"
    path.write_text('[{"name": "planted"}]')
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        got = pool._read(path)
    return f"read -> {got!r}; {str(w[0].message)[-70:] if w else 'no warning'}"


@case("cache", "a pool cache folder writable by others")
def _():
    import warnings

    from nurbs_env.scenarios import pool

    folder = TMP / "pool-cache"
    folder.mkdir()
    os.chmod(folder, 0o777)
    os.environ["NURBS_ENV_CACHE_DIR"] = str(folder)
    try:
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            got = pool._pool_folder("k")
    finally:
        del os.environ["NURBS_ENV_CACHE_DIR"]
    return f"pool folder -> {got!r}; {str(w[0].message)[-80:] if w else 'no warning'}"


# ---------------------------------------------------------------- special files
def _fifo(name: str) -> Path:
    path = TMP / name
    os.mkfifo(path)
    return path


@case("special files", "evaluate --figure <a FIFO> (stands for /dev/null)")
def _():
    path = _fifo("figure.png")
    got = cli("evaluate", "--scenario", "paper-free", "--weights", ",".join(["5"] * 16), "--figure", str(path))
    return f"{got}; still a FIFO: {stat.S_ISFIFO(os.lstat(path).st_mode)}"


@case("special files", "evaluate --animate <a FIFO>")
def _():
    path = _fifo("anim.gif")
    got = cli("evaluate", "--scenario", "paper-free", "--weights", ",".join(["5"] * 16), "--figure",
              str(TMP / "f.png"), "--animate", str(path))
    return f"{got}; still a FIFO: {stat.S_ISFIFO(os.lstat(path).st_mode)}"


@case("special files", "study folder whose runs/ is a symlink out of it")
def _():
    out, elsewhere = TMP / "sym-runs", TMP / "elsewhere-runs"
    out.mkdir()
    elsewhere.mkdir()
    (out / "runs").symlink_to(elsewhere)
    got = cli("compare", *STUDY, "--out", str(out))
    return f"{got}; written outside: {any(elsewhere.iterdir())}"


@case("special files", "study folder whose figures/ is a symlink out of it")
def _():
    out = study("sym-figures")
    elsewhere = TMP / "elsewhere-figures"
    elsewhere.mkdir()
    import shutil

    shutil.rmtree(out / "figures")
    (out / "figures").symlink_to(elsewhere)
    got = cli("plot", str(out))
    return f"{got}; written outside: {any(elsewhere.iterdir())}"


@case("special files", "a record file runs/<key>.json that is a symlink")
def _():
    out = study("sym-record")
    record = next((out / "runs").glob("*.json"))
    target = TMP / "target.json"
    target.write_text(record.read_text())
    record.unlink()
    record.symlink_to(target)
    before = target.read_text()
    got = cli("compare", *STUDY, "--out", str(out))
    return f"{got}; target unchanged: {target.read_text() == before}"


# ---------------------------------------------------------------- silent NaN / wrong cost
@case("NaN / bound", "300 via points, n_samples 100 (fitness above the bound)")
def _():
    import dataclasses

    from nurbs_env import scenarios
    base = scenarios.load("paper-free")
    return api(lambda: dataclasses.replace(base, via_joints=[[0.01 * i] * 6 for i in range(300)]))


@case("NaN / bound", "100 via points (the most), n_samples 100 and 30: fitness vs bound on 64 weights")
def _():
    from nurbs_env import PathProblem
    from nurbs_env.robots import kr15
    from nurbs_env.scenarios import random_scenario

    out = []
    for n in (100, 30):
        s = random_scenario(3, kr15(), n_via=100, n_samples=n, n_obstacles=0)
        p = PathProblem(s)
        W = np.random.default_rng(0).uniform(*s.weight_bounds, (64, p.dim))
        f = p.evaluate(W).fitness.numpy()
        out.append(f"n={n}: max {f.max():.5g} <= bound {p.fitness_bound():.5g}: {bool(f.max() <= p.fitness_bound())}")
    return "; ".join(out)


@case("NaN / bound", "velocity_limits 1e-300 with time_law topp")
def _():
    return _scenario_case(time_law="topp", velocity_limits=[1e-300] * 6)


def _scenario_case(**fields) -> str:
    import dataclasses

    from nurbs_env import PathProblem, scenarios
    base = scenarios.load("paper-free")

    def run():
        p = PathProblem(dataclasses.replace(base, **fields))
        return float(p.evaluate(np.full((1, 16), 5.0)).cost[0])
    return api(run)


@case("NaN / bound", "env rewards (fitness, log, shaped) on velocity 1e-300 / topp")
def _():
    import dataclasses

    import gymnasium as gym

    import nurbs_env  # noqa: F401
    from nurbs_env import scenarios
    s = scenarios.load("paper-free")
    return api(lambda: gym.make("nurbs_env/KR15Free-v1", reward="log",
                                scenario=dataclasses.replace(s, time_law="topp", velocity_limits=[1e-300] * 6)))


@case("NaN / bound", "torque limits that cannot hold gravity at a via point")
def _():
    return _scenario_case(time_law="topp", torque_limits=[1.0] * 6)


@case("NaN / bound", "env rewards where torque limits hold the via points only (time inf on the path)")
def _():
    import dataclasses

    import gymnasium as gym

    import nurbs_env  # noqa: F401
    from nurbs_env import PathProblem, scenarios
    s = scenarios.load("paper-free")
    p = PathProblem(s)
    need = p.robot.gravity_torques(p.via_joints).abs().amax(0)
    s = dataclasses.replace(s, time_law="topp", torque_limits=(need * 1.01 + 1e-3).tolist())
    out = []
    for kind in ("fitness", "log", "shaped"):
        env = gym.make("nurbs_env/KR15Free-v1", reward=kind, scenario=s)
        env.reset(seed=0)
        out.append(f"{kind} {env.step(np.zeros(16, np.float32))[1]:.4g}")
    return ", ".join(out)


@case("NaN / bound", "end_curvatures 1e300")
def _():
    return _scenario_case(end_curvatures=[[1e300] * 7] * 2)


@case("NaN / bound", "tangents 1e300")
def _():
    return _scenario_case(tangents=[[1e300] * 7] * 7)


# ---------------------------------------------------------------- unbounded work
@case("unbounded", "ik iterative, max_iterations 1e9")
def _():
    return _ik(1_000_000_000, 1e-5)


def _ik(iterations, tol) -> str:
    from nurbs_env.scenarios.scenario import IKSettings
    return api(lambda: IKSettings(method="iterative", max_iterations=iterations, pos_tol=tol))


@case("unbounded", "ik pos_tol 1e-300")
def _():
    return _ik(100, 1e-300)


@case("unbounded", "2,000 via points (a 200 KB file)")
def _():
    path = TMP / "via2000.toml"
    rows = ",\n".join(f"[{0.0001 * i}, -1.0, 1.0, 0.0, 0.5, 0.0]" for i in range(2000))
    path.write_text(f"via_joints = [\n{rows}\n]\n")
    return cli("evaluate", "--scenario", str(path), "--weights", ",".join(["5"] * 16))


@case("unbounded", "10,000 obstacles")
def _():
    import dataclasses

    from nurbs_env import scenarios
    base = scenarios.load("paper-free")
    return api(lambda: dataclasses.replace(base, obstacles=[[2.0, 2.0, 0.1, 0.0, 1.0]] * 10_000))


@case("unbounded", "compare --seeds 100000000")
def _():
    return cli("compare", *STUDY[:4], "--seeds", "100000000", "--out", str(TMP / "seeds"))


@case("unbounded", "compare --popsize 1e9 --budget 2e9")
def _():
    return cli("compare", *STUDY[:4], "--popsize", "1000000000", "--budget", "2000000000", "--out", str(TMP / "pop"))


@case("unbounded", "--executor ray --address of a loopback port where nothing listens")
def _():
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    return cli("compare", *STUDY, "--executor", "ray", "--address", f"127.0.0.1:{port}", "--out", str(TMP / "ray"))


# ---------------------------------------------------------------- tracebacks
@case("tracebacks", "deeply nested JSON in --weights")
def _():
    path = TMP / "deep.json"
    path.write_text(deep())
    return cli("evaluate", "--weights", str(path))


@case("tracebacks", "deeply nested TOML scenario file")
def _():
    path = TMP / "deep.toml"
    path.write_text("via_joints = " + deep(50_000) + "\n")
    return cli("evaluate", "--scenario", str(path), "--weights", "5")


@case("tracebacks", "deeply nested study.json")
def _():
    out = TMP / "deep-study"
    out.mkdir()
    (out / "study.json").write_text(deep())
    return cli("plot", str(out))


@case("tracebacks", "deeply nested --options")
def _():
    return cli("compare", *STUDY, "--options", deep(), "--out", str(TMP / "opts"))


@case("tracebacks", "deeply nested --set witness=...")
def _():
    return cli("compare", *STUDY, "--set", "witness=" + deep(), "--out", str(TMP / "wit"))


@case("tracebacks", "--animate a.gif --fps 0 (before the evaluation?)")
def _():
    return cli("evaluate", "--scenario", "paper-free", "--weights", ",".join(["5"] * 16), "--figure",
               str(TMP / "g.png"), "--animate", str(TMP / "a.gif"), "--fps", "0")


@case("tracebacks", "--optimizers 'ng:../../x'")
def _():
    return cli("compare", "--optimizers", "ng:../../x", *STUDY[2:], "--out", str(TMP / "ng"))


@case("tracebacks", "a crafted .npz of wrong shapes, then plot")
def _():
    out = study("npz-shapes")
    npz = best_npz(out)
    np.savez_compressed(npz, times=np.zeros((2, 2)), joints=np.zeros(3))
    forge(npz)
    return plot_and_read(out)


@case("tracebacks", "a torch sparse tensor to evaluate")
def _():
    import torch

    from nurbs_env import PathProblem
    p = PathProblem("paper-free")
    return api(lambda: p.evaluate(torch.full((1, 16), 5.0, dtype=torch.float64).to_sparse()))


# ---------------------------------------------------------------- a study folder from someone else
@case("foreign study", "a 3 MB .npz that decompresses to 3.4 GB, then plot")
def _():
    out = study("zip-bomb")
    npz = best_npz(out)
    with zipfile.ZipFile(npz, "a", compression=zipfile.ZIP_DEFLATED) as z:
        with z.open("bomb.npy", "w", force_zip64=True) as fh:
            header = io.BytesIO()
            np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                                          "shape": (425_000_000,)})
            fh.write(header.getvalue())
            chunk = bytes(1 << 24)
            for _ in range(200):
                fh.write(chunk)
    forge(npz)
    return f"{npz.stat().st_size / 1e6:.1f} MB file: " + plot_and_read(out)


@case("foreign study", "escape sequences in a failed record's error (terminal, report.md)")
def _():
    out = study("escapes")
    record = next((out / "runs").glob("*.json"))
    data = json.loads(record.read_text())
    data.update(status="failed", error="ValueError: \x1b[31mred\x1b[0m\x07")
    record.write_text(json.dumps(data))
    from nurbs_env import cli as c
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = c.main(["plot", str(out)])
    report = (out / "report.md").read_text()
    return f"exit {code}; raw ESC on the terminal: {chr(27) in err.getvalue()}, in report.md: {chr(27) in report}"


@case("foreign study", "best_fitness hand-edited to 0.99 (bound 0.07)")
def _():
    out = study("edited-fitness")
    record = next((out / "runs").glob("*.json"))
    data = json.loads(record.read_text())
    data["best_fitness"] = 0.99
    record.write_text(json.dumps(data))
    got = cli("plot", str(out))
    flagged = "above the scenario's fitness bound" in (out / "report.md").read_text()
    return f"{got}; flagged in report.md: {flagged}"


@case("foreign study", "a pickle inside a run's .npz")
def _():
    out = study("pickle")
    npz = best_npz(out)
    np.savez(npz, times=np.array([object()], dtype=object))
    forge(npz)
    return plot_and_read(out)


# ---------------------------------------------------------------- consistency
@case("consistency", "config.budget edited in study.json, rerun the same command")
def _():
    out = study("edited-budget")
    m = json.loads((out / "study.json").read_text())
    m["config"]["budget"] = 15
    (out / "study.json").write_text(json.dumps(m))
    return cli("compare", *STUDY, "--out", str(out))


@case("consistency", "config.budget edited, rerun with the edited value, then plot")
def _():
    out = TMP / "edited-budget"
    a = cli("compare", *STUDY[:6], "--budget", "15", *STUDY[8:], "--out", str(out))
    return f"{a} | plot: {cli('plot', str(out))[:40]}"


@case("consistency", "a --suite study moved to another folder, resumed")
def _():
    out = TMP / "suite-a"
    args = ["compare", "--optimizers", "random", "--suite", "small-v1", "--seeds", "1", "--budget", "10", "--popsize",
            "10", "--set", "n_samples=20", "--workers", "1", "--no-progress"]
    first = cli(*args, "--max-runs", "2", "--out", str(out))
    moved = TMP / "suite-b"
    out.rename(moved)
    return f"first {first[:7]}; after the move: {cli(*args, '--out', str(moved))[:60]}"


# ---------------------------------------------------------------- input handling
@case("input", "a weight of np.nextafter(10, inf)")
def _():
    from nurbs_env import PathProblem
    w = np.full(16, 5.0)
    w[3] = np.nextafter(10, np.inf)
    return api(lambda: PathProblem("paper-free").evaluate(w))


@case("input", "result.weights after mutating the input")
def _():
    import torch

    from nurbs_env import PathProblem
    w = torch.full((1, 16), 5.0, dtype=torch.float64)
    r = PathProblem("paper-free").evaluate(w)
    w[0, 0] = 7.0
    return f"result.weights[0, 0] = {float(r.weights[0, 0])} (a copy: {float(r.weights[0, 0]) == 5.0})"


@case("input", "PathProblem(dtype=torch.float16)")
def _():
    import torch

    from nurbs_env import PathProblem
    return api(lambda: PathProblem("paper-free", dtype=torch.float16))


@case("input", "--weights a complex .npy")
def _():
    np.save(TMP / "c.npy", np.full(16, 5.0 + 0j))
    return cli("evaluate", "--scenario", "paper-free", "--weights", str(TMP / "c.npy"), "--figure", str(TMP / "c.png"))


@case("input", "--weights a bool .npy")
def _():
    np.save(TMP / "b.npy", np.ones(16, bool))
    return cli("evaluate", "--scenario", "paper-free", "--weights", str(TMP / "b.npy"), "--figure", str(TMP / "b.png"))


@case("input", "bench problem --scenarios no-such")
def _():
    return cli("bench", "problem", "--scenarios", "no-such")


@case("input", "bench kinematics --batches 0")
def _():
    return cli("bench", "kinematics", "--batches", "0")


@case("input", "evaluate a batch of 0 weight vectors")
def _():
    from nurbs_env import PathProblem
    return api(lambda: PathProblem("paper-free").evaluate(np.zeros((0, 16))))


def main() -> None:
    only = sys.argv[sys.argv.index("--only") + 1] if "--only" in sys.argv else ""
    print("| # | kind | case | gives now |\n|---|---|---|---|")
    for i, (kind, text, fn) in enumerate(CASES, 1):
        if only and only not in text:
            continue
        t0 = time.perf_counter()
        try:
            got = fn()
        except BaseException as exc:  # noqa: BLE001 - the table goes on
            got = f"CASE BROKE: {type(exc).__name__}: {exc}"
        got = got.replace("|", "\\|").replace("\n", " ")
        print(f"| {i} | {kind} | {text} | {got} ({time.perf_counter() - t0:.0f} s) |", flush=True)


if __name__ == "__main__":
    main()
