"""Real processes on one study folder: concurrent writers share the work and never double
it, three starting at once are all accepted, and local workers die with a parent killed by SIGKILL."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# 6 runs of ~0.3 s each: long enough for three processes started together to overlap
STUDY = ["compare", "--optimizers", "random,pso-w", "--scenario", "paper-free", "--seeds", "3", "--budget", "120",
         "--popsize", "10", "--set", "n_samples=30", "--workers", "1", "--no-progress"]


def _env() -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return env


def _cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "nurbs_env.cli", *args], cwd=ROOT, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_three_processes_on_one_folder_share_the_runs(tmp_path):
    out = str(tmp_path / "study")
    procs = [_cli(*STUDY, "--out", out) for _ in range(3)]
    results = [p.communicate(timeout=240) for p in procs]
    for p, (stdout, stderr) in zip(procs, results):
        assert p.returncode == 0, stderr
    executed = [int(re.search(r"(\d+) runs executed now", stdout).group(1)) for stdout, _ in results]
    assert sum(executed) == 6, executed  # each run executed by exactly one process
    assert len(list((tmp_path / "study" / "runs").glob("*.json"))) == 6
    assert (tmp_path / "study" / "summary.md").is_file()


def _children(pid: int) -> list[int]:
    """Live processes whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()  # state, ppid, ...
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


def _is_worker(pid: int) -> bool:
    try:
        return b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to find the worker processes")
def test_workers_exit_when_the_parent_is_killed(tmp_path):
    study = [*STUDY[:STUDY.index("--budget")], "--budget", "4000", *STUDY[STUDY.index("--popsize"):]]
    study[study.index("--workers") + 1] = "2"
    parent = _cli(*study, "--out", str(tmp_path / "study"))
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # both workers spawned and past their initializer
            workers = [p for p in _children(parent.pid) if _is_worker(p)]
            if len(workers) == 2 and all(_threads(w) >= 2 for w in workers):
                break
            assert parent.poll() is None, parent.communicate()
            time.sleep(0.2)
        assert len(workers) == 2, "the workers did not start"
        time.sleep(1.0)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.2)
        assert not any(_alive(w) for w in workers), "workers outlived their parent"
    finally:
        if parent.poll() is None:
            parent.kill()
        for w in workers:  # orphans of a failed test must not outlive it either
            if _alive(w) and _is_worker(w):
                os.kill(w, signal.SIGKILL)


def _threads(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("Threads:"):
            return int(line.split()[1])
    return 0


@pytest.mark.parametrize("workers", [1, 2])
def test_executors_draw_items_only_as_they_can_start_them(workers):
    """A run is claimed when the executor draws it, so drawing ahead would hide it from other processes."""
    from nurbs_env.study.executors import LocalExecutor

    drawn = []

    def items():
        for i in range(-6, 0):
            drawn.append(i)
            yield i

    results = LocalExecutor(workers).map_unordered(abs, items())
    item, value = next(results)
    assert value == -item and len(drawn) <= workers
    rest = dict(results)
    assert {item: value, **rest} == {i: -i for i in range(-6, 0)}
