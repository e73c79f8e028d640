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

__all__ = ["ACTOR_LEARNING_RATE", "ALGORITHMS", "ENT_COEF_FINAL", "LEARNING_RATE_FINAL", "SB3Optimizer",
           "build_model", "one_step_defaults", "sb3_ppo", "sb3_sac", "sb3_td3"]

ALGORITHMS = ("ppo", "sac", "td3")
#: ``algo_kwargs`` key of SAC and TD3 (not an SB3 argument): the actor's own constant learning rate,
#: while ``learning_rate`` stays the critic's (SB3 gives both the same one).
ACTOR_LEARNING_RATE = "actor_learning_rate"
#: ``algo_kwargs`` key of SAC (not an SB3 argument): the float ``ent_coef`` decays geometrically from its
#: value to this one over the budget (``ent_coef * (final / ent_coef) ** (evaluations / budget)``).
ENT_COEF_FINAL = "ent_coef_final"
#: ``algo_kwargs`` key of every agent (not an SB3 argument): the float ``learning_rate`` decays
#: geometrically from its value to this one over the budget (SB3's schedule of the progress).
LEARNING_RATE_FINAL = "learning_rate_final"
TD3_ACTION_NOISE_STD = 0.1  # std of TD3's Gaussian exploration noise on the [-1, 1] action


def one_step_defaults(algorithm: str, n_envs: int, budget: int, given: dict | None = None) -> dict[str, Any]:
    """SB3 keyword arguments for one-step episodes (a contextual bandit), overridden by ``given``.

    Every episode is one step and ends ``terminated``, so no target or advantage ever bootstraps:
    ``gamma`` cannot matter and is set to 0 to say so. The rest was chosen by sweeps for the env reward
    ``"shaped"`` (``PathObjective``'s default) at 800 and 20,000 evaluations on the paper's scenarios;
    the record of every setting tried is the documentation's page ``docs/rl-baselines.md``, and
    ``examples/bench_sb3.py`` measures these defaults beside PSO-WC, CMA-ES and random search.

    - PPO: ``n_steps = max(1, 80 // n_envs)`` (rollouts of about 80 evaluations), mini-batches of a
      fifth (else a quarter, a half) of a rollout, ``learning_rate`` 3e-3 decaying geometrically to
      3e-4 over the budget (:data:`LEARNING_RATE_FINAL`: keeps the policy mean inside the action box,
      so the deterministic policy stays collision-free on ``paper-obstacle``), ``log_std_init = -1``
      (action std 0.37; SB3's std of 1 clips most of a [-1, 1] action).
    - SAC: ``gradient_steps = 5`` per vector step (SB3's 1 is 1/20 of a gradient step per evaluation
      at 20 envs), ``ent_coef = 0.3``, ``learning_rate = 1e-3``, ``net_arch = [64, 64]``,
      ``learning_starts = min(100, budget // 2)``.
    - TD3: ``learning_starts = min(400, budget // 2)`` random evaluations, ``gradient_steps = 5``, the
      critic's ``learning_rate = 1e-3`` with the actor's at 1e-5 (:data:`ACTOR_LEARNING_RATE`: with one
      fixed observation the actor is a free point that a critic-sized rate throws to a corner of the
      box), action noise std :data:`TD3_ACTION_NOISE_STD`.
    - SAC and TD3: ``buffer_size = budget``.

    Args:
        algorithm: ``"ppo"``, ``"sac"`` or ``"td3"``.
        n_envs: parallel environments (PPO's rollout length depends on it).
        budget: evaluations of the run.
        given: keyword arguments that override the defaults (``None``: none).
    """
    if algorithm == "ppo":
        n_steps = (given or {}).get("n_steps", max(1, 80 // n_envs))
        rollout = n_steps * n_envs
        parts = next(k for k in (5, 4, 2, 1) if rollout % k == 0)
        kw = {"n_steps": n_steps, "batch_size": rollout // parts, "learning_rate": 3e-3, LEARNING_RATE_FINAL: 3e-4,
              "gamma": 0.0, "policy_kwargs": {"log_std_init": -1.0}}
    elif algorithm == "sac":
        kw = {"buffer_size": max(budget, 1), "learning_starts": min(100, budget // 2), "gamma": 0.0,
              "gradient_steps": 5, "ent_coef": 0.3, "learning_rate": 1e-3,
              "policy_kwargs": {"net_arch": [64, 64]}}
    else:
        kw = {"buffer_size": max(budget, 1), "learning_starts": min(400, budget // 2), "gamma": 0.0,
              "gradient_steps": 5, "learning_rate": 1e-3, ACTOR_LEARNING_RATE: 1e-5}
    return {**kw, **(given or {})}


class SB3Optimizer:
    """A stable-baselines3 agent trained on the objective's one-step environment (see module).

    Args:
        dim, bounds, popsize, seed: as :func:`optimizers.make`; ``popsize`` is the history row
            size and the default number of parallel environments.
        algorithm: ``"ppo"``, ``"sac"`` or ``"td3"``.
        n_envs: parallel environments (default ``popsize``).
        policy: SB3 policy name (default ``"MlpPolicy"``).
        algo_kwargs: keyword arguments of the SB3 algorithm, overriding :func:`one_step_defaults`,
            plus three of this adapter: :data:`ACTOR_LEARNING_RATE` (SAC, TD3),
            :data:`ENT_COEF_FINAL` (SAC), :data:`LEARNING_RATE_FINAL` (every agent).
        action_noise_std: std of TD3's Gaussian action noise (default
            :data:`TD3_ACTION_NOISE_STD`); ignored by PPO and SAC.
        action_noise_final_std: TD3's noise std at the end of the budget, reached geometrically from
            ``action_noise_std`` (default None: constant); ignored by PPO and SAC.
        device: torch device for the agent (default ``"cpu"``).
        torch_threads: torch's thread count while it trains (restored after), default 1: the networks'
            float reductions change order with the thread count, so only a fixed count makes a seed fix
            the run on every machine (PPO at 800 evaluations differs between 1 and 2 threads otherwise);
            at 20 envs a step's evaluation is too small to use a second thread, and training is as fast
            (PPO, SAC at 20,000 on paper-free: 26-32 s on 1 or 2 threads). None: the caller's setting.

    After ``run``, ``model`` is the trained SB3 model.
    """

    def __init__(self, dim: int, bounds: Any, popsize: int = 20, seed: Any = None,
                 algorithm: str = "ppo", n_envs: int | None = None, policy: str = "MlpPolicy",
                 algo_kwargs: dict | None = None, device: str = "cpu",
                 action_noise_std: float = TD3_ACTION_NOISE_STD, action_noise_final_std: float | None = None,
                 torch_threads: int | None = 1) -> None:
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
        if not (isinstance(action_noise_std, (int, float)) and not isinstance(action_noise_std, bool)
                and action_noise_std >= 0):
            raise ValueError(f"action_noise_std must be a number >= 0; got {action_noise_std!r}")
        self.action_noise_std = float(action_noise_std)
        if action_noise_final_std is not None:
            _positive("action_noise_final_std", action_noise_final_std)
        self.action_noise_final_std = action_noise_final_std
        if torch_threads is not None and (isinstance(torch_threads, bool) or not isinstance(torch_threads, int)
                                          or torch_threads < 1):
            raise ValueError(f"torch_threads must be None or an int >= 1; got {torch_threads!r}")
        self.torch_threads = torch_threads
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
        kw = one_step_defaults(self.algorithm, self.n_envs, budget, self.algo_kwargs)
        return build_model(self.algorithm, venv, kw, seed=int(self.rng.integers(0, 2**31 - 1)),
                           policy=self.policy, device=self.device, action_noise_std=self.action_noise_std,
                           action_noise_final_std=self.action_noise_final_std)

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
            with _caller_rng_states_kept(), _torch_threads(self.torch_threads):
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


def build_model(algorithm: str, env, kwargs: dict, *, seed: int, policy: str = "MlpPolicy", device: str = "cpu",
                action_noise_std: float = TD3_ACTION_NOISE_STD, action_noise_final_std: float | None = None):
    """The SB3 model of ``algorithm`` on ``env`` from ``kwargs`` (e.g. :func:`one_step_defaults`' output),
    with this module's own keys (:data:`ACTOR_LEARNING_RATE`, :data:`ENT_COEF_FINAL`,
    :data:`LEARNING_RATE_FINAL`; a None value means unset) turned into schedules, TD3's Gaussian action
    noise (std ``action_noise_std``, decaying to ``action_noise_final_std``) unless ``kwargs`` has one,
    and a logger that writes nothing."""
    import stable_baselines3 as sb3
    from stable_baselines3.common.logger import Logger

    cls = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algorithm]
    kw = dict(kwargs)
    actor_lr = kw.pop(ACTOR_LEARNING_RATE, None)
    ent_coef_final = kw.pop(ENT_COEF_FINAL, None)
    lr_final = kw.pop(LEARNING_RATE_FINAL, None)
    if lr_final is not None:
        lr0 = _positive("learning_rate", kw.get("learning_rate"))
        lr1 = _positive(LEARNING_RATE_FINAL, lr_final)
        kw["learning_rate"] = lambda remaining: lr0 * (lr1 / lr0) ** (1.0 - remaining)
    if actor_lr is not None and algorithm == "ppo":
        raise ValueError(f"{ACTOR_LEARNING_RATE!r} applies to 'sac' and 'td3' only; got it for 'ppo'")
    if ent_coef_final is not None and algorithm != "sac":
        raise ValueError(f"{ENT_COEF_FINAL!r} applies to 'sac' only; got it for {algorithm!r}")
    if ent_coef_final is not None and isinstance(kw.get("ent_coef"), str):
        raise ValueError(f"{ENT_COEF_FINAL!r} needs a float 'ent_coef'; got ent_coef={kw['ent_coef']!r}")
    noise_final = action_noise_final_std if algorithm == "td3" else None
    if actor_lr is not None or ent_coef_final is not None or noise_final is not None:
        cls = _scheduled(cls, actor_lr, ent_coef_final, noise_final)
    if algorithm == "td3" and "action_noise" not in kw:
        from stable_baselines3.common.noise import NormalActionNoise

        d = env.action_space.shape[0]
        kw["action_noise"] = NormalActionNoise(np.zeros(d), np.full(d, action_noise_std))
    model = cls(policy, env, seed=seed, device=device, verbose=0, **kw)
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default logger makes a temp folder
    return model


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise ValueError(f"{name} must be a number > 0; got {value!r}")
    return float(value)


def _scheduled(cls, actor_lr: float | None, ent_coef_final: float | None, noise_final: float | None):
    """A subclass of the SB3 off-policy ``cls`` with, at every ``train`` call (t = the share of the
    budget spent): the actor's optimiser at the constant ``actor_lr``; SAC's fixed entropy coefficient
    at ``c0 * (ent_coef_final / c0) ** t``; TD3's Gaussian action noise std at
    ``s0 * (noise_final / s0) ** t`` (c0, s0: the values the model was built with; None: unchanged)."""
    actor_lr = None if actor_lr is None else _positive(ACTOR_LEARNING_RATE, actor_lr)
    ent_coef_final = None if ent_coef_final is None else _positive(ENT_COEF_FINAL, ent_coef_final)
    noise_final = None if noise_final is None else _positive("action_noise_final_std", noise_final)

    class Scheduled(cls):
        def _update_learning_rate(self, optimizers) -> None:
            super()._update_learning_rate(optimizers)  # sets every optimiser to the schedule's rate
            t = 1.0 - self._current_progress_remaining
            if actor_lr is not None:
                for group in self.actor.optimizer.param_groups:
                    group["lr"] = actor_lr
            if ent_coef_final is not None:
                c0 = float(self.ent_coef)
                self.ent_coef_tensor.fill_(c0 * (ent_coef_final / c0) ** t)
            if noise_final is not None and self.action_noise is not None:
                noises = getattr(self.action_noise, "noises", [self.action_noise])
                for noise in noises:
                    if not hasattr(noise, "_sigma0"):
                        noise._sigma0 = np.array(noise._sigma, dtype=np.float64)
                    noise._sigma = noise._sigma0 * (noise_final / noise._sigma0) ** t

    Scheduled.__name__ = cls.__name__
    return Scheduled


@contextlib.contextmanager
def _torch_threads(threads: int | None):
    """torch's thread count set to ``threads`` inside (None: unchanged), the caller's restored after."""
    import torch

    before = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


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
