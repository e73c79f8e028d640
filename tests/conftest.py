"""Shared fixtures."""

from __future__ import annotations

import nurbs_env  # noqa: F401  (before torch: its OpenMP wait policy, see nurbs_env._openmp)
import pytest
import torch


@pytest.fixture(scope="module")
def one_torch_thread():
    """Small batches: one torch thread is faster, and far faster on a shared, loaded machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(params=["compiled", "torch"])
def backend(request):
    """Each backend of :mod:`nurbs_env.backend` in turn (the names of ``nurbs_env.backend.BACKENDS``): the
    Backend object, with the process-wide switch set to it for the test, so that ``PathProblem`` and
    ``ScenarioBatch`` (``kernels=None``) evaluate on it. The tests that take this fixture are the contract every
    backend is held to; the compiled one is skipped, visibly, where numba is not installed."""
    from nurbs_env import kernels
    from nurbs_env.backend import BACKENDS, get

    assert request.param in BACKENDS
    if request.param == "compiled" and not kernels.available():
        pytest.skip("numba is not installed: no compiled backend")
    with kernels.enabled(request.param == "compiled"):
        yield get(request.param)

