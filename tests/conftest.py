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
