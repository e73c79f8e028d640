"""A tiny study on a local Ray instance gives the same records as the in-process executor."""

from __future__ import annotations

import pytest

from nurbs_env.study import compare
from nurbs_env.study.executors import RayExecutor, make_executor
from nurbs_env.study.results import StudyData
from nurbs_env.study.tables import run_rows

from study_helpers import SMALL

ray = pytest.importorskip("ray", reason="ray is not installed (extra nurbs-env[ray])")

CONFIG = dict(optimizers=["pso-w", "random"], scenario="paper-free", seeds=1, budget=20, popsize=10,
              scenario_overrides=SMALL)


@pytest.fixture(scope="module")
def ray_executor():
    if ray.is_initialized():  # pragma: no cover - another module left one running
        ray.shutdown()
    with RayExecutor(num_cpus=1) as executor:
        try:
            executor._ensure_initialised()  # ray.init(num_cpus=1, include_dashboard=False, ...)
        except Exception as exc:  # pragma: no cover - depends on the machine
            pytest.skip(f"a local Ray instance could not start here: {exc}")
        yield executor
    assert not ray.is_initialized(), "closing the executor must shut down the local instance it started"


def _table(out):
    return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in run_rows(StudyData.load(out))]


def test_a_tiny_study_on_local_ray(tmp_path, ray_executor):
    outcome = compare.compare(tmp_path / "ray", executor=ray_executor, render=False, **CONFIG)
    assert outcome.complete and len(outcome.executed) == 2 and not outcome.failed
    local = compare.compare(tmp_path / "local", render=False, **CONFIG)
    assert local.complete
    assert _table(tmp_path / "ray") == _table(tmp_path / "local")
    again = compare.compare(tmp_path / "ray", executor=ray_executor, render=False, **CONFIG)
    assert not again.executed and len(again.skipped) == 2


def test_make_executor_names():
    assert make_executor("local", workers=3).workers == 3
    with pytest.raises(ValueError, match="'local' or 'ray'"):
        make_executor("dask")


def test_an_address_where_nothing_listens_fails_within_the_timeout():
    import socket
    import time

    from nurbs_env.study.executors import RAY_CONNECT_TIMEOUT, check_address_answers

    assert RAY_CONNECT_TIMEOUT == 10.0
    with socket.socket() as server:  # a port that was free a moment ago: nothing listens on it once closed
        server.bind(("127.0.0.1", 0))
        port = server.getsockname()[1]
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        t0 = time.monotonic()
        with pytest.raises(ConnectionError, match=rf"^address '{address}': no Ray cluster answers at "
                                                  rf"127\.0\.0\.1:{port} within 10 s \("):
            check_address_answers(address)
        assert time.monotonic() - t0 < RAY_CONNECT_TIMEOUT
    with socket.socket() as server:  # something listening answers at once
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        check_address_answers(f"127.0.0.1:{server.getsockname()[1]}", timeout=1.0)
    check_address_answers("auto")  # left to Ray: it finds the cluster itself


def test_the_ray_executor_checks_its_address_before_ray_init(monkeypatch):
    import socket

    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        port = server.getsockname()[1]
    executor = RayExecutor(address=f"127.0.0.1:{port}")
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", lambda **kw: pytest.fail("ray.init must not be reached"))
    with pytest.raises(ConnectionError, match="no Ray cluster answers"):
        executor._ensure_initialised()
