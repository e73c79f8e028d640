"""The one weights/action check: ``PathProblem.evaluate`` and the envs' ``step`` refuse the same
non-real input with the same message (objects, strings, bools and complex numbers are refused, not
converted with the imaginary part dropped)."""

from __future__ import annotations

import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

import nurbs_env  # noqa: F401 - registers the env ids
from nurbs_env.envs.vector_env import PathVectorEnv
from nurbs_env.problem import PathProblem
from nurbs_env.validation import check_weights, real_array

pytestmark = pytest.mark.usefixtures("one_torch_thread")

MESSAGE = "must be an array of real numbers (int or float); got"
NON_REAL = {
    "object": np.array([0.1] * 15 + [object()], dtype=object),
    "string": np.array(["0.1"] * 16),
    "bool": np.ones(16, dtype=bool),
    "complex": np.full(16, 0.1 + 0.5j),
    "torch-complex": torch.full((16,), 0.1 + 0.5j),
    "torch-bool": torch.ones(16, dtype=torch.bool),
}


@pytest.fixture(scope="module")
def problem():
    return PathProblem("paper-free")


@pytest.mark.parametrize("kind", sorted(NON_REAL))
def test_evaluate_and_both_envs_refuse_non_real_input_alike(problem, kind):
    value = NON_REAL[kind]
    with pytest.raises(ValueError) as from_problem:
        problem.evaluate(value)
    assert str(from_problem.value).startswith(f"weights {MESSAGE}")
    env = gym.make("nurbs_env/KR15Free-v1").unwrapped
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning: refused, not cast
        with pytest.raises(ValueError) as from_env:
            env.step(value)
    assert str(from_env.value).startswith(f"action {MESSAGE}")
    assert str(from_env.value).removeprefix("action") == str(from_problem.value).removeprefix("weights")
    venv = PathVectorEnv(2, problem)
    venv.reset(seed=0)
    batch = value[None].repeat(2, 0) if isinstance(value, np.ndarray) else value[None].repeat(2, 1)
    with pytest.raises(ValueError, match=re.escape(f"action {MESSAGE}")):
        venv.step(batch)


def test_real_input_passes_unchanged_in_value():
    assert real_array([1, 2], "x").dtype == np.float64
    t = torch.arange(3, dtype=torch.float32)
    assert real_array(t, "x") is t
    w = check_weights(np.full((2, 16), 3), 16, (np.ones(16), np.full(16, 10.0)), torch.float64, "cpu")
    assert w.shape == (2, 16) and w.dtype == torch.float64 and bool((w == 3).all())
    with pytest.raises(ValueError, match=r"weights must have shape \(B, 16\)"):
        check_weights(np.ones((2, 8)), 16, (np.ones(16), np.full(16, 10.0)), torch.float64, "cpu")


def test_a_result_holds_a_copy_of_the_callers_weights():
    from nurbs_env import PathProblem

    problem = PathProblem("paper-free")
    for given in (torch.full((1, problem.dim), 5.0, dtype=torch.float64), np.full((1, problem.dim), 5.0),
                  torch.full((problem.dim,), 5.0, dtype=torch.float64)):
        result = problem.evaluate(given)
        given[..., 0] = 7.0  # the caller reuses its buffer
        assert float(result.weights[0, 0]) == 5.0
    w = torch.full((1, problem.dim), 5.0, dtype=torch.float64, requires_grad=True)
    assert problem.check_weights(w).requires_grad  # the copy keeps the graph


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16, torch.complex64, torch.complex128, torch.int64,
                                   "float64"])
def test_path_problem_refuses_unsupported_dtypes(dtype):
    with pytest.raises(ValueError) as info:
        PathProblem("paper-free", dtype=dtype)
    message = str(info.value)
    assert message.startswith("dtype must be one of torch.float32, torch.float64") and "\n" not in message
    assert message.endswith(f"got {dtype!r}")


def test_path_problem_supported_dtypes_are_the_two_floats():
    from nurbs_env.problem import SUPPORTED_DTYPES

    assert SUPPORTED_DTYPES == (torch.float32, torch.float64)
    assert PathProblem("paper-free", dtype=torch.float64).dtype == torch.float64
