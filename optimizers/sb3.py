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
    ``gamma`` cannot matter and is set to 0 to say so. The rest was chosen for the env reward
    ``"shaped"`` (``PathObjective``'s default), by the screens of the last part below; the first
    sweep, at 800 evaluations with the reward ``"log"``, chose PPO's settings and the starting point
    of SAC's and TD3's (``examples/bench_sb3.py --budgets 800 --reward log``; figures: best /
    deterministic-policy fitness on ``paper-obstacle``, policy feasible in k of n seeds; PSO-WC,
    CMA and random search reach 0.0362, 0.0373 and 0.0304 there, 2 seeds; these PPO and SAC
    figures predate a change of the cost on main, which lowered every fitness: the current 5-seed
    table is in ``examples/bench_sb3.py``):

    - PPO (seeds 0-2): ``n_steps = max(1, 80 // n_envs)`` (a rollout of ~80 evaluations: 10
      updates per 800), ``learning_rate = 3e-3``, ``policy_kwargs = {"log_std_init": -1}`` (action
      std 0.37; SB3's 1 clips most of a [-1, 1] action): 0.0336 / 0.0293, 3/3 (paper-free 0.0398 /
      0.0364). The previous default, rollouts of 320 with std 1: 0.0345 / 0.0097, 1/3 (free 0.0395
      / 0.0309); ``log_std_init=-1`` alone: 0.0208 / 0.0, 0/3; with ``learning_rate=1e-3``: 0.0348 /
      0.0287, 3/3 (free 0.0396 / 0.0313). Mini-batches: a fifth (or quarter, half) of a rollout.
      At 20,000 evaluations (2 loaded cores) PPO beats random search on ``paper-obstacle`` (5
      seeds, ``examples/bench_sb3.py``) but not on ``paper-free`` (seeds 0-1): 0.0276 against
      0.0296 (random search's 0.0296 was an artefact of the wrist singular band, fixed in session 6:
      it now reaches 0.0273, which PPO beats). Every setting tried there (seed 0) ends in the same basin: lr 3e-4, ``n_steps=16``
      with lr 1e-3, ``log_std_init=0``, and that with ``ent_coef=0.01``: 0.0275-0.0276. So these
      defaults stay.
    - SAC (seeds 0-1; superseded below): ``gradient_steps = 5`` per vector step (SB3's 1 is 1/20 of a gradient step
      per evaluation at 20 envs), ``ent_coef = 0.01``: 0.0361 / 0.0158, 1/2. SB3's defaults
      (``gradient_steps=1``, ``ent_coef="auto"``, 3 seeds): 0.0315 / 0.0, 0/3 (its mean never left
      the all-equal weights); ``gradient_steps=5`` with "auto": 0.0329 / 0.0, 0/2; with 0.001:
      0.0324 / 0.0164, 1/2; ``gradient_steps=20``: 0.0341 / 0.0, 0/3 at 3x the time.
    - TD3 (seeds 0-1; superseded below but ``learning_starts`` and the noise):
      ``learning_starts = min(400, budget // 2)`` random evaluations, ``learning_rate = 1e-4``,
      action noise std 0.1: 0.0326 / 0.0, 0/2, no saturated component.
      SB3's defaults (``learning_starts=100``, lr 1e-3): 0.0000 (no feasible path found), 31 % of
      the policy's components at +-1; with ``gradient_steps=5``: 0.0000, 97 % saturated (noise 0.1
      or 0.3). Re-measured after the cost changes on main (5 seeds, paper-obstacle, 800
      evaluations; best mean, policy feasible in k of 5, share of saturated components; random
      search 0.0247 over 2 seeds): these defaults 0.0244, 0/5, 0.00; noise 0.05: 0.0243 (with
      ``learning_starts=600``: 0.0247), noise 0.3: 0.0144, noise 0.5: 0.0147 (2 seeds found no
      feasible path), ``learning_starts=200`` with noise 0.3: 0.0095; ``gradient_steps`` 5 or 10
      (noise 0.3): 0.0144, 0/5; ``gradient_steps=5``, lr 1e-3: 0.0147, saturated 1.00;
      ``net_arch=[64, 64]``, ``gradient_steps=10``, lr 1e-3: 0.0244, 1/5, saturated 0.72;
      ``gradient_steps=20``, lr 3e-4, ``batch_size=128``: 0.0245, 1/5, saturated 0.99, 3x the time.
      In every setting the best path is one of the warm-up's (SB3 adds the action noise to the
      uniform warm-up actions too, hence the spread with the noise); only ``gradient_steps=20``
      improved on it, in 2 of 5 seeds, by 1 %. So at 800 evaluations TD3 is random search with
      half the budget: no setting tried beats random search, and none is adopted over these.
      Why, at 20,000 (``paper-obstacle``, seed 0, 2 loaded cores): with one fixed observation the
      actor is a free point in the action box that climbs the critic, and it runs to the corners
      of the box, where the critic extrapolates; the colliding region there scores a flat -11..-9
      (log reward), which gives it no slope back. These defaults: best 0.0255, policy infeasible,
      75 % of its components at +-1 (245 s); ``learning_starts=2000``, ``gradient_steps=20`` (one
      per evaluation), lr 1e-3: best 0.0255 (the same value to 4 digits: a path of the random warm-up
      both share), policy infeasible, 100 % at +-1 (1,295 s). Random search's
      5-seed mean there is 0.0254: TD3 ties it with its warm-up and adds nothing after it, so
      TD3's target (beat random search at 20,000) is not met.
    - SAC and TD3: ``buffer_size = budget``; SAC ``learning_starts = min(100, budget // 2)``.

    The shaped reward (session 4, main at 924a042, env reward ``"shaped"`` of
    :func:`nurbs_env.envs.core.reward`: ``"log"`` plus a slope inside the infeasible region; 5 seeds
    unless said; 2 shared cores, loaded). It is what the SB3 agents should learn from:

    - At 800 evaluations on ``paper-obstacle`` with the first sweep's defaults (log -> shaped): PPO
      best 0.0203 -> 0.0256 (median 0.0253 -> 0.0257), policy feasible 4/5 -> 5/5; SAC 0.0200 -> 0.0250,
      1/5 -> 2/5; TD3 0.0244 -> 0.0244, 0/5 -> 0/5 (no longer saturated: 0.00). On ``paper-free``
      (no obstacles, so only the IK failures get the slope) PPO 0.0274 -> 0.0274, 5/5.
    - At 4,000 evaluations on ``paper-obstacle`` (seeds 0-1; random search 0.0250, 5 seeds): SAC
      with the previous defaults 0.0252 (policy 0.0201, 2/2, 97 s a run); with ``net_arch=[64, 64]``
      and ``learning_rate=1e-3`` (2x faster): ``ent_coef`` 0.001: 0.0245 (2/2, 66 % of the policy at
      +-1), 0.01: 0.0253 (2/2), 0.1: 0.0255 (2/2), 0.3: 0.0257 (policy 0.0230, 2/2), 1.0 (seed 0):
      0.0257, policy infeasible (the mean stays in the collisions, the samples find the paths). TD3
      (best, policy, feasible, saturated): the previous defaults 0.0249, 0.0, 0/2, 0.00;
      ``gradient_steps=5`` with ``learning_rate`` 1e-3: 0.0255 (seed 0), 0.0, saturated 1.00; 1e-4:
      0.0253, 0.0, 0/2, 0.94; 3e-5: 0.0249, 0.0, 0/2, 0.00 (the critic too slow); critic 1e-3 with
      the actor at ``actor_learning_rate=1e-5``: 0.0253, 0.0232, 2/2, 0.00. The actor's output is a
      free point (its observation never changes), moved by Adam steps of the full rate on every
      weight that feeds it, which is why a rate that suits the critic throws it to a corner.
    - Adopted: SAC ``ent_coef=0.3``, ``learning_rate=1e-3``, ``net_arch=[64, 64]``; TD3
      ``gradient_steps=5``, ``learning_rate=1e-3``, ``actor_learning_rate=1e-5``, measured at 20,000
      straight away (no time was left for a 20,000 sweep of SAC and TD3: 3-10 minutes a run here).
      At 20,000 on ``paper-obstacle`` (best mean (median); policy mean, feasible in k of 5; random
      search 0.0254 (0.0254), CMA 0.0105 (0.0000), PSO-WC 0.0209 (0.0261)): PPO 0.0261 (0.0261),
      0.0253, 5/5; SAC 0.0257 (0.0257), 0.0245, 5/5 (the SAC of the previous defaults, seed 0:
      0.0252, 494 s against 280 s); TD3 0.0254 (0.0252), 0.0246, 5/5 (previous defaults, seed 0:
      0.0255, policy infeasible, 75 % at +-1). On ``paper-free`` (random search 0.0282 (0.0273); 0.0273
      (0.0273) since the band fix of session 6, see ``examples/bench_sb3.py``; CMA 0.0276 (0.0276)): PPO 0.0276 (0.0276), 0.0270, 5/5; SAC 0.0273 (0.0273), 0.0264, 5/5; TD3 0.0272
      (0.0272), 0.0258, 5/5. So PPO and SAC beat random search on ``paper-obstacle`` and TD3 ties
      it; on ``paper-free`` none beat random search's mean, which two seeds' artefact paths set (since
      session 6's fixes PPO beats it, SAC narrowly (exact Mann-Whitney p = 0.048) and TD3 does not,
      ``examples/bench_sb3.py``), and SAC stays below CMA there; every deterministic policy after
      20,000 steps is collision-free on ``paper-obstacle``. At 800 the SAC default loses its policy
      (0/5 feasible on ``paper-obstacle``, best 0.0201 (0.0251)): its entropy keeps the mean wide.

    Session 5 (main at b628dbc; 20,000 evaluations, seeds 0-1 unless said; 2 shared cores, load 6-8;
    a run: best, the best found after the first 10 % of the budget, the median fitness of the last
    10 % of the evaluations, the deterministic policy). What the agents do late in training, and the
    schedules tried on it (:data:`LEARNING_RATE_FINAL`, :data:`ENT_COEF_FINAL`,
    ``action_noise_final_std``: geometric decays over the budget; none is a default):

    - TD3 on ``paper-obstacle`` (seed 0; the default's 5-seed means 0.0254, policy 0.0246): noise 0.1 -> 0.01: best
      0.02548, already after 10 % (a warm-up path), late 0.0243, policy 0.0244; that with
      ``actor_learning_rate=3e-5``: 0.02548, late 0.0245, policy 0.0244; noise 0.3 -> 0.01: 0.02506,
      late 0.0238, policy 0.0237. The actor climbs the critic from the all-equal action to the nearest
      collision-free basin (0.0243-0.0245) and stays there, below the best of its own uniform warm-up;
      less noise late only samples that basin more finely, a faster actor finds the same one. TD3 does
      not beat random search there (its target is not met).
    - SAC on ``paper-free`` (CMA's median 0.02762): ``ent_coef`` 0.3 -> 0.003: 0.02729 / 0.02733, late
      0.0266 / 0.0265, policy 0.0269 / 0.0267; 0.3 -> 1e-4 (seed 0): 0.02727, late 0.0270, policy 0.0270.
      Its best comes in the first 10 % (0.0272-0.0273) in every run: the policy settles in a basin below
      PPO's and CMA's (0.0276), and the entropy is not what holds it there. At 800 on
      ``paper-obstacle`` (5 seeds) the decay to 1e-4 gives best 0.0242 (median 0.0243; the default
      0.0201 (0.0251)), policy feasible 1/5 (0/5) with 56-100 % of its components at +-1. Not adopted.
    - PPO on ``paper-free``: learning rate 3e-3 -> 3e-5: 0.02760 / 0.02760, late 0.02759, policy 0.02760
      (31 % of its components at +-1): converged to the point the default reaches, 0.07 % below CMA's
      median. The spread of a uniform action from the start (``policy_kwargs={"log_std_init": -0.55}``,
      std 0.58): 0.02759 / 0.02761, late 0.0274 / 0.0272. Not adopted; PPO's target there is missed by
      that margin (5 seeds of the default on b628dbc: 0.02759-0.02761 against CMA's 0.02762 in every
      seed). On b628dbc PPO's default policy at 20,000 on ``paper-obstacle`` is collision-free in 3 of 5
      seeds (5/5 on 924a042; best unchanged, 0.0261), 81 % of the colliding ones' components at +-1.
    - PPO on ``paper-obstacle``, the colliding seeds 0-1 (default best 0.02607 / 0.02614): learning rate
      3e-3 -> 3e-5: 0.02574 / 0.02609, policy feasible 0.0254 / 0.0259; 3e-3 -> 3e-4: 0.02624 / 0.02600,
      policy feasible 0.0262 / 0.0260. Adopted: ``LEARNING_RATE_FINAL = 3e-4`` for PPO. 5 seeds at
      20,000 (best mean (median); policy, feasible in k of 5; against the constant 3e-3 on b628dbc):
      ``paper-free`` 0.0276 (0.0276), per seed 0.02760-0.02761; policy 0.0276, 5/5 (0.0276 (0.0276),
      0.02759-0.02761; policy 0.0270, 5/5); ``paper-obstacle`` 0.0261 (0.0260), per seed 0.02600-0.02624;
      policy 0.0260, 5/5 (0.0261 (0.0261), 0.02598-0.02623; policy 0.0153, 3/5). At 800: ``paper-free``
      0.0273 (0.0273), policy 0.0269, 5/5 (0.0274 (0.0274), 0.0273, 5/5: a little worse); ``paper-obstacle``
      0.0255 (0.0255), policy 0.0243, 5/5 (0.0255 (0.0256), 0.0195, 4/5). The rate's decay keeps the
      policy mean inside the box (33-54 % of its components at +-1 instead of 70 %), where its
      deterministic action is the point it sampled; CMA's paper-free median 0.02762 is still not reached.

    Session 7 (main at c50a175, 20,000 evaluations, best per seed; none adopted; run before the adapter's
    ``torch_threads=1`` default, when an SB3 run depended on the thread count: 2 torch threads for PPO and
    the warm start, 1 for SAC and TD3 with the geometric map):

    - A geometric action map ``w = lower (upper / lower) ** ((a + 1) / 2)`` (the cost depends only on the
      weights' ratios, ``tests/test_problem.py``, so it turns that invariance into a translation along
      (1, ..., 1)). PPO, 5 seeds: ``paper-free`` 0.027580-0.027614 (median 0.027591; seeds 0-1 above CMA's
      0.027603, the others below; the affine map's 0.027594-0.027601 on 2 threads), policy 5/5; ``paper-obstacle``
      0.02599-0.02620 (median 0.02616; affine 0.02597-0.02616), policy 5/5. SAC and TD3, seeds 0-1:
      paper-free 0.02728 / 0.02731 and 0.02732 / 0.02722, paper-obstacle 0.0256 / 0.0258 and 0.02507 /
      0.02548: as with the affine map.
    - The actor warm-started at the best action of the warm-up (its output regressed onto that action,
      the observation being constant) at the first ``train`` call, seeds 0-1: TD3 paper-free 0.02707 /
      0.02741 (its policy drifts off that point: 0.0267 / 0.0254), paper-obstacle 0.02563 / 0.02464; SAC
      paper-free 0.02734 / 0.02737, paper-obstacle 0.02571 / 0.02567. The critic's local slope at the
      best point is not accurate enough to climb from it.
    - PPO on ``paper-free``, 5 seeds, 2 torch threads (the default there: 0.027594-0.027601, median 0.027598;
      CMA's 0.027603):
      ``learning_rate_final=3e-5``: 0.027577-0.027597 (median 0.027589); ``n_epochs=20``: 0.027584-0.027602
      (0.027596, 2x the time); ``log_std_init=-1.5``: 0.027586-0.027602 (0.027594).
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
