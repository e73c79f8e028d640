"""A study on a real two-node Ray cluster started here with ``ray start``: the runs land on both nodes, import
the package Ray shipped to them (``py_modules``), keep the user's runtime environment, and give the same
records as the local executor to the bit.

The two nodes are two ``ray start --block`` processes on this machine (a head and a node that joins it with
another node address, 127.0.0.2, as Ray allows on one host); each ``--block`` process stops the Ray processes it
started when it is terminated, which the test does in a ``finally``. The cluster's runs (through the user's
``--runtime-env``), the drivers and the local reference run with ``NURBS_ENV_KERNELS=0`` (the torch path): the
package shipped to the nodes is a fresh copy, whose kernels would be compiled again on each node (minutes).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from nurbs_env.study.executors import PACKAGES, RayExecutor, package_runtime_env
from nurbs_env.study.results import StudyData
from nurbs_env.study.tables import run_rows

ray = pytest.importorskip("ray", reason="ray is not installed (extra nurbs-env[ray])")

ROOT = Path(__file__).resolve().parents[1]
RAY = Path(sys.executable).with_name("ray")
STUDY = ["--optimizers", "pso-w,random", "--scenario", "paper-free", "--seeds", "2", "--budget", "20",
         "--popsize", "10", "--set", "n_samples=30", "--no-progress"]
USER_ENV = {"env_vars": {"NURBS_ENV_KERNELS": "0"}}  # a user's runtime_env: kept, and the torch path on the nodes


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _node_env() -> dict:
    """The nodes' environment: no PYTHONPATH (they must not see this source tree), no usage reporting."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "RAY_ADDRESS")}
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    return env


def _start_node(args: list[str], log: Path, cwd: str) -> subprocess.Popen:
    ports = ["--dashboard-agent-listen-port", "--dashboard-agent-grpc-port", "--runtime-env-agent-port",
             "--metrics-export-port", "--node-manager-port"]
    port_args = [a for flag in ports for a in (flag, str(_free_port()))]
    with open(log, "wb") as out:
        return subprocess.Popen([str(RAY), "start", "--block", "--num-cpus", "1", "--object-store-memory",
                                 str(80 * 2**20), "--disable-usage-stats", *port_args, *args],
                                stdout=out, stderr=subprocess.STDOUT, env=_node_env(), cwd=cwd,
                                start_new_session=True)


def _stop(node: subprocess.Popen) -> None:
    """Terminate a ``ray start --block`` process (it stops the processes it started) and wait for it."""
    if node.poll() is None:
        node.send_signal(signal.SIGTERM)
        try:
            node.wait(timeout=30)
        except subprocess.TimeoutExpired:  # pragma: no cover - a node that does not stop
            os.killpg(node.pid, signal.SIGKILL)
            node.wait(timeout=10)


def _cli(args: list[str], cwd: str) -> subprocess.CompletedProcess:
    """``nurbs-env ARGS`` in a new process working in ``cwd``, on the torch path (as the nodes)."""
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env.update(PYTHONPATH=str(ROOT), RAY_USAGE_STATS_ENABLED="0", NURBS_ENV_KERNELS="0")
    return subprocess.run([sys.executable, "-m", "nurbs_env.cli", *args], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=120)


def _table(out: Path) -> list[dict]:
    return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in run_rows(StudyData.load(out))]


def _wait_for_nodes(address: str, count: int, nodes: list[subprocess.Popen], logs: list[Path], runtime_env: dict,
                    timeout: float = 60) -> list[str]:
    """Connect this process to the cluster (a job in ``runtime_env``) and wait until ``count`` nodes are alive;
    their ids."""
    deadline = time.monotonic() + timeout
    while True:
        for node, log in zip(nodes, logs):
            if node.poll() is not None:
                pytest.skip(f"a Ray node could not start here (exit {node.returncode}): "
                            f"{log.read_text(errors='replace')[-400:]}")
        try:
            if not ray.is_initialized():
                ray.init(address=address, include_dashboard=False, log_to_driver=False, runtime_env=runtime_env)
            alive = [n["NodeID"] for n in ray.nodes() if n["Alive"]]
            if len(alive) >= count:
                return alive
        except ConnectionError:
            pass
        if time.monotonic() > deadline:
            pytest.skip(f"the {count}-node Ray cluster did not come up within {timeout:g} s")
        time.sleep(0.5)


def test_a_compare_study_on_a_two_node_cluster_matches_the_local_executor(tmp_path, monkeypatch):
    if not RAY.is_file():  # pragma: no cover - ray installed without its console script
        pytest.skip(f"no `ray` command beside the interpreter ({RAY})")
    if ray.is_initialized():  # pragma: no cover - another module left one running
        ray.shutdown()
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    nodes_cwd = tempfile.mkdtemp(prefix="node")  # the nodes start outside this source tree
    port = _free_port()
    address = f"127.0.0.1:{port}"
    logs = [tmp_path / "head.log", tmp_path / "node.log"]
    nodes: list[subprocess.Popen] = []
    try:
        nodes.append(_start_node(["--head", "--port", str(port), "--node-ip-address", "127.0.0.1",
                                  "--include-dashboard", "false", "--dashboard-port", str(_free_port()),
                                  "--temp-dir", temp],
                                 logs[0], nodes_cwd))
        deadline = time.monotonic() + 60
        while not _answers(port):
            if nodes[0].poll() is not None or time.monotonic() > deadline:
                pytest.skip(f"the Ray head could not start here: {logs[0].read_text(errors='replace')[-400:]}")
            time.sleep(0.5)
        nodes.append(_start_node(["--address", address, "--node-ip-address", "127.0.0.2"], logs[1], nodes_cwd))
        # the job the executor starts: the user's keys and the package shipped (this tree is not installed)
        job_env = RayExecutor(address=address, runtime_env=USER_ENV).job_runtime_env()
        assert job_env == {**USER_ENV, "py_modules": [str(ROOT / name) for name in PACKAGES]}
        # Ray puts a driver's working folder on its workers' path: the drivers work outside this source tree
        monkeypatch.chdir(nodes_cwd)
        node_ids = _wait_for_nodes(address, 2, nodes, logs, job_env)
        # a task of that job imports the package from Ray's copy, not from the driver's tree
        where = ray.get(ray.remote(num_cpus=1)(
            lambda: (__import__("nurbs_env").__file__, os.environ.get("NURBS_ENV_KERNELS"))).remote(), timeout=60)
        assert not where[0].startswith(str(ROOT)) and "runtime_resources" in where[0], where
        assert where[1] == "0", where
        ray.shutdown()

        cluster = _cli(["compare", *STUDY, "--out", str(tmp_path / "cluster"), "--executor", "ray",
                        "--address", address, "--cpus-per-run", "1", "--runtime-env", json.dumps(USER_ENV)], nodes_cwd)
        assert cluster.returncode == 0, cluster.stderr[-2000:]
        placement = [line for line in cluster.stdout.splitlines() if line.startswith("ray: ")]
        assert placement and placement[0].startswith("ray: 4 runs on 2 nodes ("), cluster.stdout
        for node_id in node_ids:
            assert node_id[:12] in placement[0], (node_ids, placement)

        local = _cli(["compare", *STUDY, "--out", str(tmp_path / "local"), "--workers", "1"], nodes_cwd)
        assert local.returncode == 0, local.stderr[-2000:]
        cluster_rows, local_rows = _table(tmp_path / "cluster"), _table(tmp_path / "local")
        assert len(cluster_rows) == 4 and cluster_rows == local_rows
    finally:
        if ray.is_initialized():
            ray.shutdown()
        for node in reversed(nodes):
            _stop(node)
        shutil.rmtree(temp, ignore_errors=True)
        shutil.rmtree(nodes_cwd, ignore_errors=True)


def _answers(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
    except OSError:
        return False
    return True


def test_the_runtime_environment_keeps_the_users_keys_and_adds_the_package(tmp_path):
    user = {"env_vars": {"A": "1"}, "py_modules": ["/somewhere/mine"], "working_dir": str(tmp_path),
            "pip": ["six"]}
    frozen = json.dumps(user, sort_keys=True)
    merged = package_runtime_env(user, ship=True)
    assert json.dumps(user, sort_keys=True) == frozen  # not modified
    assert {k: v for k, v in merged.items() if k != "py_modules"} == {k: v for k, v in user.items()
                                                                   if k != "py_modules"}
    assert merged["py_modules"] == ["/somewhere/mine"] + [str(ROOT / name) for name in PACKAGES]
    assert "PYTHONPATH" not in merged["env_vars"]
    assert package_runtime_env(merged, ship=True) == merged  # the package is not added twice
    assert package_runtime_env(user, ship=False) == user
    assert package_runtime_env(None, ship=False) == {}
    # this tree is a source tree or an editable install, not a regular install: the default ships it
    assert package_runtime_env(None)["py_modules"] == [str(ROOT / name) for name in PACKAGES]
    with pytest.raises(ValueError, match=r"^runtime_env must be a dict \(a Ray runtime environment\) or None; "
                                         r"got \['pip'\]$"):
        package_runtime_env(["pip"])


@pytest.mark.parametrize("kwargs, message", [
    ({"cpus_per_task": 0}, r"^cpus_per_task must be a finite number > 0; got 0$"),
    ({"cpus_per_task": float("nan")}, r"^cpus_per_task must be a finite number > 0; got nan$"),
    ({"gpus_per_task": -1}, r"^gpus_per_task must be a finite number >= 0; got -1$"),
    ({"gpus_per_task": True}, r"^gpus_per_task must be a finite number >= 0; got True$"),
    ({"runtime_env": "pip"}, r"^runtime_env must be a dict \(a Ray runtime environment\) or None; got 'pip'$"),
])
def test_the_ray_executor_refuses_bad_resources(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RayExecutor(**kwargs)


@pytest.mark.parametrize("flags, message", [
    (["--cpus-per-run", "0"], "--cpus-per-run must be a finite number > 0; got 0.0"),
    (["--gpus-per-run", "-0.5"], "--gpus-per-run must be a finite number >= 0; got -0.5"),
    (["--cpus-per-run", "inf"], "--cpus-per-run must be a finite number > 0; got inf"),
    (["--runtime-env", "[1]"], "--runtime-env must be a JSON object (a Ray runtime environment); got '[1]'"),
    (["--runtime-env", "{"], "--runtime-env must be a JSON object (a Ray runtime environment): "),
])
def test_the_cli_refuses_bad_ray_settings(flags, message, tmp_path, capsys):
    from nurbs_env import cli

    code = cli.main(["compare", *STUDY, "--out", str(tmp_path / "s"), "--executor", "ray", *flags])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"nurbs-env compare: error: {message}") and err.count("\n") == 1, err
    assert not (tmp_path / "s").exists()


def test_the_cli_refuses_ray_settings_without_the_ray_executor(tmp_path, capsys):
    from nurbs_env import cli

    code = cli.main(["compare", *STUDY, "--out", str(tmp_path / "s"), "--gpus-per-run", "1"])
    err = capsys.readouterr().err
    assert code == 2 and err == ("nurbs-env compare: error: --gpus-per-run needs --executor ray; got --executor "
                                 "local with --gpus-per-run 1.0\n"), err


def test_make_executor_passes_the_ray_settings_and_the_local_executor_refuses_them():
    from nurbs_env.study.executors import make_executor

    executor = make_executor("ray", address="auto", cpus_per_run=2, gpus_per_run=0.5, runtime_env=USER_ENV)
    assert (executor.cpus_per_task, executor.gpus_per_task, executor.runtime_env) == (2.0, 0.5, USER_ENV)
    assert executor.describe() == "ray (auto, 2 CPU + 0.5 GPU per run)"
    assert make_executor("ray").describe() == "ray (local instance, 1 CPU per run)"
    with pytest.raises(ValueError, match=r"^gpus_per_run is a Ray setting: it needs executor 'ray'; got executor "
                                         r"'local' with gpus_per_run=1$"):
        make_executor("local", gpus_per_run=1)
