"""The path problem as the batched objective the ``optimizers`` package minimises.

``optimizers`` imports nothing from ``nurbs_env``: it sees a callable ``(B, D) -> (B,)`` with
``bounds``, and where an optimiser can use more (the SB3 baseline) it asks the objective for it
through a documented method, here :meth:`PathObjective.make_sb3_vec_env`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

__all__ = ["PathObjective"]


class PathObjective:
    """The cost f of a :class:`~nurbs_env.PathProblem` as a batched numpy objective to minimise.

    Args:
        problem: a PathProblem, or a scenario (Scenario, built-in name, TOML path) to build one on.
        dtype, device, robot: used only when ``problem`` is a scenario.
        reward: the reward of :meth:`make_sb3_vec_env`'s env, one of ``nurbs_env.envs.core.REWARDS``:
            "shaped" (default: ``log(fitness / bound)`` with a slope inside the infeasible region, which
            the SB3 baselines' defaults were chosen for; see ``optimizers.sb3.one_step_defaults``), "log"
            or "fitness".

    Attributes:
        problem: the PathProblem evaluated.
        dim: D = 16.
        bounds: (lower (D,), upper (D,)) float64 numpy, the weight bounds.
    """

    def __init__(
        self,
        problem: Any,
        *,
        dtype: torch.dtype = torch.float64,
        device: str | torch.device = "cpu",
        robot: Any = None,
        reward: str = "shaped",
    ) -> None:
        from nurbs_env.envs.core import check_reward

        self.reward = check_reward(reward)
        if not hasattr(problem, "evaluate"):
            from nurbs_env.problem import PathProblem

            problem = PathProblem(problem, robot=robot, dtype=dtype, device=device)
        self.problem = problem
        lower, upper = problem.bounds
        self.bounds = (np.asarray(lower, dtype=np.float64).copy(), np.asarray(upper, dtype=np.float64).copy())
        self.dim = int(problem.dim)

    def __call__(self, x) -> np.ndarray:
        """Cost f (B,) float64 of weights x (B, D) (or (D,) -> (1,)); out of bounds -> ValueError."""
        return self.problem.evaluate(x).cost.detach().to("cpu", torch.float64).numpy().copy()

    def make_sb3_vec_env(self, num_envs: int, seed: int | None = None):
        """An SB3 VecEnv of ``num_envs`` one-step episodes on this problem, for the SB3 baseline.

        Actions are ``Box(-1, 1, (D,), float32)`` mapped affinely onto :attr:`bounds`; the reward is
        :attr:`reward`'s; every step's
        info holds ``"value"`` (the cost f this objective returns for ``info["weights"]``) besides
        each cost term. ``seed`` applies at the VecEnv's first ``reset()``.
        """
        from nurbs_env.envs.sb3_vec_env import PathSB3VecEnv
        from nurbs_env.envs.vector_env import PathVectorEnv

        env = PathSB3VecEnv(PathVectorEnv(num_envs, self.problem, reward=self.reward))
        if seed is not None:
            env.seed(seed)
        return env
