"""``nurbs-env bench kinematics``: configurations/s of fk, fk+jacobian, one IK iteration and RNEA,
ours (batched torch) beside pinocchio in a Python loop, by batch size.

Headline: fk+jacobian and rnea at batch 10,000 against their targets, and ours / pinocchio.
"""

from __future__ import annotations

import argparse
import math

import torch

from ..robots import kr15
from ..rotations import matrix_to_quaternion
from .harness import CLOCKS, Headline, count, headline, seconds, timeit

HELP = "configurations/s of fk, fk+jacobian, one IK iteration and rnea"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``nurbs-env bench kinematics``."""
    parser.add_argument("--batches", type=count, nargs="+", default=[1, 100, 10_000, 100_000])
    parser.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    parser.add_argument("--pin-items", type=count, default=2000, help="configurations per pinocchio loop")
    parser.add_argument("--min-time", type=seconds, default=0.2, help="seconds per timing round")
    parser.add_argument("--clock", choices=tuple(CLOCKS), default="wall",
                        help="wall time (default) or process CPU time (robust to a busy machine with --threads 1)")


def _pinocchio_kr15():
    """The KR15 as a pinocchio model built from the MDH table, or None without pinocchio."""
    try:
        import pinocchio as pin
    except ImportError:
        return None
    from .pinocchio_models import chain_model, kr15_arrays

    model = chain_model(*kr15_arrays())
    frame = model.addFrame(pin.Frame("flange", model.njoints - 1, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    return pin, model, model.createData(), frame


def _pinocchio_rates(pin_setup, q, target, n_items: int, min_time: float, clock: str) -> dict[str, float]:
    """Configurations/s of pinocchio in a Python loop over ``n_items`` configurations, per task."""
    import numpy as np

    pin, model, data, frame = pin_setup
    qs = q[:n_items].double().cpu().numpy()
    qd = np.full_like(qs, 0.3)
    qdd = np.full_like(qs, -0.2)
    rot_t = [pin.Quaternion(*t[3:]).toRotationMatrix() for t in target[:n_items].double().cpu().numpy()]
    pos_t = target[:n_items, :3].double().cpu().numpy()
    eye = 1e-6 * np.eye(6)

    def fk():
        for x in qs:
            pin.forwardKinematics(model, data, x)
            pin.updateFramePlacement(model, data, frame)

    def fk_jac():
        for x in qs:
            pin.computeJointJacobians(model, data, x)
            pin.updateFramePlacement(model, data, frame)
            pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED)

    def ik_iteration():
        for x, r_t, p_t in zip(qs, rot_t, pos_t):
            pin.computeJointJacobians(model, data, x)
            pose = pin.updateFramePlacement(model, data, frame)
            jac = pin.getFrameJacobian(model, data, frame, pin.LOCAL_WORLD_ALIGNED)
            err = np.concatenate((p_t - pose.translation, pin.log3(r_t @ pose.rotation.T)))
            _ = x + jac.T @ np.linalg.solve(jac @ jac.T + (err @ err) * np.eye(6) + eye, err)

    def rnea():
        for x, v, a in zip(qs, qd, qdd):
            pin.rnea(model, data, x, v, a)

    n = len(qs)
    return {name: n / timeit(f, min_time=min_time, clock=clock) for name, f in
            (("fk", fk), ("fk+jacobian", fk_jac), ("ik iteration", ik_iteration), ("rnea", rnea))}


def _fmt_rate(rate: float | None) -> str:
    if rate is None:
        return "n/a"
    return f"{rate / 1e6:.3f} M/s" if rate >= 1e5 else f"{rate / 1e3:.1f} k/s"


def run(args: argparse.Namespace) -> list[Headline]:
    """Print a table of configurations/s, ours vs pinocchio in a Python loop."""
    dtype = getattr(torch, args.dtype)
    robot = kr15(dtype=dtype)
    gen = torch.Generator().manual_seed(0)
    lo, hi = robot.joint_limits.clamp(-math.pi, math.pi)
    biggest = max(args.batches)
    q_all = lo + (hi - lo) * torch.rand(biggest, robot.dof, generator=gen, dtype=dtype)  # (N, 6)
    pose = robot.fk(q_all)
    target_all = torch.cat((pose[:, :3, 3], matrix_to_quaternion(pose[:, :3, :3])), -1)  # (N, 7)
    q_start = q_all + 0.2  # a start near each target
    pin_setup = _pinocchio_kr15()
    pin_rates = (_pinocchio_rates(pin_setup, q_start, target_all, args.pin_items, args.min_time, args.clock)
                 if pin_setup else {})
    ik_steps = 5
    try:
        robot.rnea(q_all[:1], q_all[:1], q_all[:1])
        rnea_error = None
    except Exception as err:  # dynamics missing or broken: still print the rest
        rnea_error = f"{type(err).__name__}: {err}"

    print(f"kinematics benchmark: KR15, {args.dtype}, torch {torch.__version__}, "
          f"{torch.get_num_threads()} thread(s), {args.clock} clock; pinocchio: "
          + (f"Python loop over {min(args.pin_items, biggest)} configurations, 1 thread" if pin_setup else "not installed"))
    print(f"'ik iteration': robot.ik with {ik_steps} iterations, tolerances 1e-300 (every item stays "
          "active), time / iterations; pinocchio: the same DLS step per configuration")
    if rnea_error:
        print(f"rnea: unavailable ({rnea_error})")
    timing = dict(min_time=args.min_time, clock=args.clock)
    print(f"{'task':<14}{'batch':>9}{'ours':>14}{'pinocchio':>14}{'ours/pin':>10}")
    targets = {"fk+jacobian": 2e6, "rnea": 1.5e6}  # configurations/s at batch 10,000
    rows: list[Headline] = []
    for task in ("fk", "fk+jacobian", "ik iteration", "rnea"):
        for b in args.batches:
            q = q_all[:b].contiguous()
            if task == "fk":
                seconds = timeit(lambda: robot.fk(q), **timing)
            elif task == "fk+jacobian":
                seconds = timeit(lambda: robot.fk_jacobian(q), **timing)
            elif task == "ik iteration":
                tgt, q0 = target_all[:b].contiguous(), q_start[:b].contiguous()
                seconds = timeit(lambda: robot.ik(tgt, q0, max_iterations=ik_steps, pos_tol=1e-300,
                                                  rot_tol=1e-300), **timing) / ik_steps
            else:
                if rnea_error:
                    continue
                qd, qdd = torch.full_like(q, 0.3), torch.full_like(q, -0.2)
                seconds = timeit(lambda: robot.rnea(q, qd, qdd), **timing)
            ours = b / seconds
            theirs = pin_rates.get(task)
            ratio = f"{ours / theirs:.2f}" if theirs else "n/a"
            print(f"{task:<14}{b:>9}{_fmt_rate(ours):>14}{_fmt_rate(theirs):>14}{ratio:>10}", flush=True)
            if b == 10_000 and task in targets:
                rows.append(headline("kinematics", f"{task}, batch 10,000", ours, "config/s", at_least=targets[task]))
                if theirs:
                    rows.append(headline("kinematics", f"{task}, batch 10,000: ours / pinocchio", ours / theirs, "x"))
    return rows
