"""Ctrl-C stays an interrupt: SIGINT sent at many moments (inside the compiled kernels included) raises
``KeyboardInterrupt`` from ``evaluate``, stops a study (exit 130 from the CLI, in-process and with worker
processes) without storing a run as failed, and resuming gives the uninterrupted study's records bit for bit."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from nurbs_env import PathProblem, scenarios
from nurbs_env._interrupts import interrupt_in, keeps_interrupts, raise_if_interrupted
from nurbs_env.study import compare
from nurbs_env.study.runner import run_study
from nurbs_env.study.runs import run_safely
from nurbs_env.study.store import StudyStore

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not hasattr(signal, "pthread_kill"), reason="needs POSIX signals")


@pytest.fixture(autouse=True)
def ctrl_c_raises():
    """Python's own SIGINT handler for the test: a test runner started in the background (``cmd &`` in a
    non-interactive shell, nohup) inherits SIGINT ignored, and Python then keeps it ignored."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def _default_sigint() -> None:
    """For a child process: SIGINT back to its default disposition, so that Python installs its handler."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupted(fn, delay: float):
    """``fn()`` with SIGINT sent to this process ``delay`` s after the start: ``("KeyboardInterrupt", None)``,
    ``("returned", value)`` (the signal then landed after it, and was absorbed here), or the error's text."""
    timer = threading.Timer(delay, os.kill, (os.getpid(), signal.SIGINT))
    value = None
    try:
        try:
            timer.start()  # inside the try: a short delay may interrupt start() itself
            value = fn()
        finally:
            timer.join()
    except KeyboardInterrupt:
        return "KeyboardInterrupt", None
    except Exception as exc:  # noqa: BLE001 - what the tests look for
        return f"{type(exc).__name__}: {exc}", None
    return "returned", value


def test_an_error_that_carries_an_interrupt_is_raised_as_the_interrupt():
    def kernel_like():  # what numba gives: a SystemError whose chain ends in the KeyboardInterrupt
        try:
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as ki:
                raise SystemError("<function _numba_unpickle> returned a result with an exception set") from ki
        except SystemError:
            raise SystemError("CPUDispatcher(<function track_paths>) returned a result with an exception set")

    with pytest.raises(SystemError) as plain:
        kernel_like()
    assert interrupt_in(plain.value) is not None and interrupt_in(ValueError("x")) is None
    with pytest.raises(KeyboardInterrupt):
        keeps_interrupts(kernel_like)()
    with pytest.raises(ValueError, match="untouched"):  # other errors pass unchanged
        keeps_interrupts(lambda: (_ for _ in ()).throw(ValueError("untouched")))()


def test_sigint_at_24_moments_of_evaluate_raises_keyboard_interrupt_every_time():
    problem = PathProblem(scenarios.load("paper-obstacle"))
    w = torch.linspace(1.0, 10.0, 8 * 16, dtype=torch.float64).reshape(8, 16)
    problem.evaluate(w)  # compiled and warm
    t0 = time.perf_counter()
    problem.evaluate(w)
    one = time.perf_counter() - t0
    rng = random.Random(0)
    def loop():  # until the signal arrives (or, where it never does, for a few seconds)
        deadline = time.perf_counter() + max(2.0, 50.0 * one)
        while time.perf_counter() < deadline:
            problem.evaluate(w)

    outcomes = [_interrupted(loop, rng.uniform(0.0, 3.0 * one))[0] for _ in range(24)]  # over a few calls' stages
    assert outcomes == ["KeyboardInterrupt"] * 24, outcomes
    assert torch.equal(problem.evaluate(w).cost, problem.evaluate(w).cost)  # still usable afterwards


# ---------------------------------------------------------------------------------------------- studies

CONFIG = dict(optimizers=["random", "pso-w"], scenario="paper-free", seeds=3, budget=160, popsize=10,
              scenario_overrides={"n_samples": 30})
CLI_STUDY = ["compare", "--optimizers", "random,pso-w", "--scenario", "paper-free", "--seeds", "3", "--budget", "160",
             "--popsize", "10", "--set", "n_samples=30", "--no-progress"]
TIMES = ("wall_time", "total_time")


def _records(out: Path) -> dict[str, tuple[dict, dict]]:
    """key -> (record without wall times, arrays) of every stored run."""
    found = {}
    for path in sorted((out / "runs").glob("*.json")):
        record = json.loads(path.read_text())
        for key in TIMES:
            record.pop(key, None)
        record.get("history", {}).pop("wall_time", None)
        with np.load(path.with_suffix(".npz")) as z:
            arrays = {k: z[k] for k in z.files}
        found[record["key"]] = (record, arrays)
    return found


def _same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for key in a:
        assert a[key][0] == b[key][0], key  # every float of the record, exactly
        assert sorted(a[key][1]) == sorted(b[key][1])
        for name, x in a[key][1].items():
            assert np.array_equal(x, b[key][1][name]), (key, name)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("full") / "study"
    assert compare.compare(out, render=False, **CONFIG).complete
    return _records(out)


def _open(out: Path):
    cfg = compare.compare_config(**CONFIG)
    cfg_specs = compare.compare_specs(cfg)
    from nurbs_env.study.runner import scenario_hashes, stamp

    cfg, specs = stamp(cfg, cfg_specs, scenario_hashes(cfg_specs))
    return StudyStore.create_or_open(out, compare.KIND, cfg, runs=[s.to_dict() for s in specs]), specs


def test_sigint_at_20_moments_of_an_in_process_study_stores_no_failed_run(tmp_path, uninterrupted):
    out = tmp_path / "study"
    rng = random.Random(1)
    signals = interrupted = 0
    while signals < 20:
        store, specs = _open(out)
        what, outcome = _interrupted(lambda: run_study(store, specs), rng.uniform(0.0, 0.6))
        signals += 1
        assert what in ("KeyboardInterrupt", "returned"), f"an interrupt became {what}"
        interrupted += what == "KeyboardInterrupt"
        if outcome is not None:
            assert not outcome.failed
            if outcome.complete:
                break
    statuses = [r["status"] for r in store.records()]
    assert "failed" not in statuses and interrupted >= 5, (statuses, interrupted)
    store, specs = _open(out)
    assert run_study(store, specs).complete
    _same(_records(out), uninterrupted)


class _DroppedInterrupt:
    """Ctrl-C while Python runs this object's ``__del__``: Python cannot propagate the ``KeyboardInterrupt``
    from there and drops it (as from a weakref callback or a garbage-collector callback)."""

    def __del__(self):
        signal.raise_signal(signal.SIGINT)


def test_a_ctrl_c_that_python_drops_still_stops_the_study_at_the_next_run(tmp_path, capfd):
    store, specs = _open(tmp_path / "study")
    calls, hook = [], sys.unraisablehook

    def run_fn(spec):
        calls.append(spec.key)
        if len(calls) == 1:
            _DroppedInterrupt()  # collected at once, its KeyboardInterrupt dropped
        return run_safely(spec)

    with pytest.raises(KeyboardInterrupt):
        run_study(store, specs, run_fn=run_fn)
    assert len(calls) == 1 and [r["status"] for r in store.records()] == ["ok"]  # the run itself finished
    assert "Exception ignored" not in capfd.readouterr().err
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert sys.unraisablehook is hook
    raise_if_interrupted()  # the interrupt belonged to that study: nothing left to raise after it
    store, specs = _open(tmp_path / "study")
    outcome = run_study(store, specs)
    assert outcome.complete and len(outcome.skipped) == 1


def test_the_study_keeps_a_sigint_handler_it_did_not_install(tmp_path):
    store, specs = _open(tmp_path / "study")
    seen = []
    mine = lambda signum, frame: seen.append(signum)  # noqa: E731
    signal.signal(signal.SIGINT, mine)

    def run_fn(spec):
        signal.raise_signal(signal.SIGINT)
        assert signal.getsignal(signal.SIGINT) is mine
        return run_safely(spec)

    assert run_study(store, specs, run_fn=run_fn, max_runs=2).executed and seen == [signal.SIGINT] * 2
    assert signal.getsignal(signal.SIGINT) is mine


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
                OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_stops_a_cli_study_with_130_and_resuming_gives_the_uninterrupted_runs(tmp_path, uninterrupted,
                                                                                   workers):
    out = tmp_path / "study"
    command = [sys.executable, "-m", "nurbs_env.cli", *CLI_STUDY, "--workers", str(workers), "--out", str(out)]
    proc = subprocess.Popen(command, cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True,  # its own process group, as a terminal's
                            preexec_fn=_default_sigint)
    deadline = time.monotonic() + 180
    while proc.poll() is None and time.monotonic() < deadline and not list(out.glob("runs/*.json")):
        time.sleep(0.01)
    time.sleep(0.1)  # a run in flight (each takes ~0.3 s)
    assert proc.poll() is None, "the study ended before the interrupt"
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the whole group, workers included
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr, stderr
    statuses = [json.loads(p.read_text())["status"] for p in out.glob("runs/*.json")]
    assert statuses and "failed" not in statuses and len(statuses) < 6, statuses
    if workers == 1:  # rerun the same command (it draws the figures too)
        resumed = subprocess.run(command, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=240)
        assert resumed.returncode == 0, resumed.stderr
        assert f"{6 - len(statuses)} runs executed now, {len(statuses)} already stored, 0 failed now" in resumed.stdout
    else:  # the same study resumed in this process (results do not depend on the executor)
        outcome = compare.compare(out, render=False, **CONFIG)
        assert outcome.complete and len(outcome.skipped) == len(statuses) and not outcome.failed
    _same(_records(out), uninterrupted)
