"""stable-baselines3 agents as black-box optimisers: ``sb3-ppo``, ``sb3-sac``, ``sb3-td3``.

The agent learns a (state-free) policy on a one-step environment built from the objective;
each environment step is one evaluation. This is a *self-driven* optimiser: it has no ask/tell,
:func:`optimizers.minimize` hands it the run through :meth:`SB3Optimizer.run`.

Environment used by ``run(objective, ...)``:

- **The objective's own vector env**, when the objective has a method

  ``objective.make_sb3_vec_env(num_envs: int) -> stable_baselines3.common.vec_env.VecEnv``

  returning ``num_envs`` environments with action space ``Box(-1, 1, (D,))`` and any
  observation space. Its reward is the paper's **fitness, a value to MAXIMISE**; the adapter
  never reads the reward as the objective. Instead every step's ``info`` dict must carry
  ``info["value"]``: the **minimised** objective value of that step's design (a finite float),
  and may carry ``info["x"]``: the design vector (D,) in the objective's units (without it the
  adapter maps the action with :func:`optimizers.sb3_envs.action_to_x`). Every step of every
  env counts as one evaluation, whatever the episode length. The adapter closes the vec env
  at the end of the run.
- **Otherwise** :class:`optimizers.sb3_envs.ObjectiveVecEnv`: action in ``[-1, 1]^D`` mapped
  affinely to the bounds, reward ``-value``, observation ``zeros(1)``, one step per episode,
  and one ``objective(X (num_envs, D))`` call per step.

Budget and history: a run uses exactly ``budget`` evaluations. When ``num_envs`` does not
divide it, the last vector step is cut: only its first ``budget % num_envs`` actions are
evaluated, by one ``objective(X)`` call with ``X = action_to_x(actions)``, and training ends
there (SB3 stops before it stores or learns from that step). One history row (and one callback
status) per ``popsize`` evaluations, i.e. per vector step with the default
``num_envs = popsize``; its mean and median are those of the row's ``popsize`` values; a
remainder of fewer evaluations gets a last, shorter row. Non-finite values raise
``ValueError``.

Randomness: the agent is seeded with an int drawn from the generator of ``seed``; note that
SB3 itself seeds the global ``random``, ``numpy`` and ``torch`` generators when seeded; the adapter
saves the caller's states of those generators and restores them when training ends.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

import contextlib
import random

from ._extras import require
from .base import Recorder, Result, Status, check_budget, check_problem, make_rng

__all__ = ["ALGORITHMS", "SB3Optimizer", "sb3_ppo", "sb3_sac", "sb3_td3"]

ALGORITHMS = ("ppo", "sac", "td3")


def _algo_kwargs(algorithm: str, n_envs: int, budget: int, given: dict) -> dict[str, Any]:
    """Defaults for a one-step bandit, overridden by the ``given`` algo_kwargs."""
    if algorithm == "ppo":
        n_steps = given.get("n_steps", max(1, 320 // n_envs))  # rollouts of ~320 evaluations
        # lr 3e-3 (SB3: 3e-4): on a 16-D shifted sphere, 2000 evaluations, SB3's default barely
        # moves the policy mean (best 88, random search 73); 3e-3 reaches 57.
        kw = {"n_steps": n_steps, "batch_size": max(1, (n_steps * n_envs) // 5),
              "learning_rate": 3e-3}
    else:
        kw = {"buffer_size": max(budget, 1), "learning_starts": min(100, budget // 2)}
    return {**kw, **given}


class SB3Optimizer:
    """A stable-baselines3 agent trained on the objective's one-step environment (see module).

    Args:
        dim, bounds, popsize, seed: as :func:`optimizers.make`; ``popsize`` is the history row
            size and the default number of parallel environments.
        algorithm: ``"ppo"``, ``"sac"`` or ``"td3"``.
        n_envs: parallel environments (default ``popsize``).
        policy: SB3 policy name (default ``"MlpPolicy"``).
        algo_kwargs: keyword arguments of the SB3 algorithm (override the defaults: PPO
            ``n_steps = 320 // n_envs``, ``batch_size = n_steps * n_envs // 5``,
            ``learning_rate = 3e-3``;
            SAC/TD3
            ``buffer_size = budget``, ``learning_starts = min(100, budget // 2)``; TD3 Gaussian
            action noise of std 0.1).
        device: torch device for the agent (default ``"cpu"``).

    After ``run``, ``model`` is the trained SB3 model.
    """

    def __init__(self, dim: int, bounds: Any, popsize: int = 20, seed: Any = None,
                 algorithm: str = "ppo", n_envs: int | None = None, policy: str = "MlpPolicy",
                 algo_kwargs: dict | None = None, device: str = "cpu") -> None:
        require("stable_baselines3", "sb3", f"the 'sb3-{algorithm}' optimiser")
        self.dim, self.lower, self.upper, self.popsize = check_problem(dim, bounds, popsize)
        if algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}; got {algorithm!r}")
        self.n_envs = self.popsize if n_envs is None else n_envs
        if isinstance(self.n_envs, bool) or not isinstance(self.n_envs, int) or self.n_envs < 1:
            raise ValueError(f"n_envs must be an integer >= 1; got {n_envs!r}")
        self.name = f"sb3-{algorithm}"
        self.algorithm = algorithm
        self.policy = policy
        self.algo_kwargs = dict(algo_kwargs or {})
        self.device = device
        self.rng = make_rng(seed)
        self.model = None

    def _vec_env(self, objective: Any):
        make_vec = getattr(objective, "make_sb3_vec_env", None)
        if callable(make_vec):
            venv = make_vec(self.n_envs)
            shape = getattr(venv.action_space, "shape", None)
            if venv.num_envs != self.n_envs or shape != (self.dim,):
                raise ValueError(
                    f"make_sb3_vec_env({self.n_envs}) must return {self.n_envs} envs with action "
                    f"shape ({self.dim},); got {venv.num_envs} envs, action shape {shape}"
                )
            return venv, "make_sb3_vec_env"
        from .sb3_envs import ObjectiveVecEnv

        return ObjectiveVecEnv(objective, self.dim, (self.lower, self.upper), self.n_envs), "objective"

    def _model(self, venv, budget: int):
        import stable_baselines3 as sb3

        cls = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[self.algorithm]
        kw = _algo_kwargs(self.algorithm, self.n_envs, budget, self.algo_kwargs)
        if self.algorithm == "td3" and "action_noise" not in kw:
            from stable_baselines3.common.noise import NormalActionNoise

            kw["action_noise"] = NormalActionNoise(np.zeros(self.dim), np.full(self.dim, 0.1))
        from stable_baselines3.common.logger import Logger

        seed = int(self.rng.integers(0, 2**31 - 1))
        model = cls(self.policy, venv, seed=seed, device=self.device, verbose=0, **kw)
        model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default logger makes a temp folder
        return model

    def run(self, objective: Callable[[np.ndarray], Any], budget: int,
            callbacks: Sequence[Callable[[Status], Any]] = ()) -> Result:
        """Train on ``objective`` for at most ``budget`` evaluations; see the module docstring."""
        from stable_baselines3.common.callbacks import BaseCallback

        budget = check_budget(budget, self.popsize)
        if self.n_envs > budget:
            raise ValueError(f"budget must be >= n_envs ({self.n_envs}); got {budget}")
        venv, source = self._vec_env(objective)
        tracker = _Tracker(self, budget, callbacks)
        venv = _ActionRecorder(venv, objective, self.lower, self.upper)

        class _Step(BaseCallback):
            def _on_step(self) -> bool:
                n = venv.evaluated
                tracker.observe(self.locals["infos"][:n], venv.last_actions[:n])
                remaining = budget - tracker.evaluations
                if not tracker.done and remaining < venv.num_envs:
                    venv.cut = remaining  # the next step evaluates only what the budget has left
                return not tracker.done

        try:
            with _caller_rng_states_kept():
                self.model = self._model(venv, budget)
                self.model.learn(total_timesteps=budget, callback=_Step())
        finally:
            tracker.finish()
            venv.close()
        info = {"algorithm": self.algorithm, "n_envs": self.n_envs, "env": source}
        return Result(tracker.x_best, tracker.f_best, tracker.evaluations, len(tracker.rows),
                      history=tracker.recorder.history(), stop=tracker.stop, info=info)

    def __repr__(self) -> str:
        return f"SB3Optimizer(name={self.name!r}, dim={self.dim}, n_envs={self.n_envs})"


def _ActionRecorder(venv, objective, lower: np.ndarray, upper: np.ndarray):
    """Wrap ``venv`` so the actions of the last step are kept (``last_actions``, (n, D)) and a
    step can be cut: with ``cut = r`` set, the next step evaluates ``objective`` on the first r
    actions only (``evaluated = r``) and returns placeholder observations, zero rewards and
    ``done`` for all envs (the run ends at that step, nothing learns from them)."""
    from stable_baselines3.common.vec_env.base_vec_env import VecEnvWrapper

    from .base import evaluate
    from .sb3_envs import VALUE_KEY, X_KEY, action_to_x

    class ActionRecorder(VecEnvWrapper):
        last_actions = None
        cut: int | None = None
        evaluated = 0
        _obs = None

        def step_async(self, actions: np.ndarray) -> None:
            self.last_actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)
            if self.cut is None:
                self.venv.step_async(actions)

        def step_wait(self):
            if self.cut is None:
                self.evaluated = self.num_envs
                out = self.venv.step_wait()
                self._obs = out[0]
                return out
            r, self.cut = self.cut, None
            X = action_to_x(self.last_actions[:r], lower, upper)                  # (r, D)
            values = evaluate(objective, X, "raise")                              # (r,)
            infos = [{VALUE_KEY: float(v), X_KEY: x} for v, x in zip(values, X)]
            infos += [{} for _ in range(self.num_envs - r)]
            self.evaluated = r
            return (self._obs, np.zeros(self.num_envs, dtype=np.float32),
                    np.ones(self.num_envs, dtype=bool), infos)

        def reset(self):
            self._obs = self.venv.reset()
            return self._obs

    return ActionRecorder(venv)


class _Tracker:
    """Counts evaluations, keeps the best so far and emits a history row per popsize values."""

    def __init__(self, opt: SB3Optimizer, budget: int, callbacks) -> None:
        self.opt, self.budget = opt, budget
        self.recorder = Recorder(budget, callbacks)
        self.rows = self.recorder._rows
        self.evaluations = 0
        self.f_best, self.x_best = math.inf, None
        self._buffer: list[float] = []
        self._row_best = math.inf
        self.stop: dict[str, Any] = {}
        self.done = False

    def observe(self, infos: Sequence[dict], actions: np.ndarray) -> None:
        from .sb3_envs import VALUE_KEY, X_KEY, action_to_x

        try:
            values = np.array([info[VALUE_KEY] for info in infos], dtype=np.float64)  # (n,)
        except KeyError:
            raise ValueError(
                f"each step's info must carry info[{VALUE_KEY!r}], the minimised objective "
                f"value (see optimizers.sb3); got keys {sorted(infos[0])}"
            ) from None
        if not np.all(np.isfinite(values)):
            raise ValueError(f"info[{VALUE_KEY!r}] values must be finite; got {values}")
        i = int(np.argmin(values))
        if values[i] < self.f_best:
            x = infos[i].get(X_KEY)
            if x is None:
                x = action_to_x(actions[i], self.opt.lower, self.opt.upper)
            self.f_best, self.x_best = float(values[i]), np.array(x, dtype=np.float64)
        self.evaluations += values.size
        self._buffer.extend(values.tolist())
        P = self.opt.popsize
        while len(self._buffer) >= P and "callback" not in self.stop:
            self._emit(self._buffer[:P])
            del self._buffer[:P]
        if not self.done and self.evaluations >= self.budget:
            self.stop, self.done = {"budget": self.budget}, True

    def _emit(self, values: list[float]) -> None:
        n = self.evaluations - len(self._buffer) + len(values)
        self._row_best = min(self._row_best, min(values))  # best within the first n values
        info = {"algorithm": self.opt.algorithm}
        if self.recorder.record(n, self._row_best, self.x_best, np.asarray(values), info):
            self.stop, self.done = {"callback": True}, True

    def finish(self) -> None:
        if self._buffer and "callback" not in self.stop:
            self._emit(self._buffer)
        self._buffer = []
        self.recorder.close()


def _factory(algorithm: str):
    def factory(dim: int, bounds: Any, popsize: int = 20, seed: Any = None,
                **config: Any) -> SB3Optimizer:
        return SB3Optimizer(dim, bounds, popsize, seed, algorithm=algorithm, **config)

    factory.__name__ = f"sb3_{algorithm}"
    factory.__doc__ = f"Make the 'sb3-{algorithm}' optimiser; see :class:`SB3Optimizer`."
    return factory


sb3_ppo = _factory("ppo")
sb3_sac = _factory("sac")
sb3_td3 = _factory("td3")


@contextlib.contextmanager
def _caller_rng_states_kept():
    """Restore the global ``random``, ``numpy`` and ``torch`` generator states that SB3's seeding changes."""
    import torch

    states = random.getstate(), np.random.get_state(), torch.random.get_rng_state()
    try:
        yield
    finally:
        random.setstate(states[0])
        np.random.set_state(states[1])
        torch.random.set_rng_state(states[2])
