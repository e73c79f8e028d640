"""The golden results: fixed weight vectors and what the objective gives them, stored as exact values.

``python tests/golden.py --write`` regenerates ``tests/golden/objective.json`` (do it only when the objective is
meant to change: then move :data:`nurbs_env.objective_version.OBJECTIVE_VERSION` and register the new digest,
printed by the command, in :data:`nurbs_env.objective_version.GOLDEN_DIGESTS`). ``python tests/golden.py`` compares the
current code with the file and prints the first differences.

Cases: both paper scenarios, two seeded random scenarios with obstacles (one of them timed by TOPP-RA under
acceleration limits), and paper-obstacle under TOPP-RA; the weight vectors are seeded uniform draws in
[1, 10] plus the all-ones and all-tens vectors. Floats are written as ``float.hex`` strings.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).with_name("golden") / "objective.json"
#: acceleration limits [rad/s^2] of the TOPP-RA cases
ACCELERATIONS = (5.0, 5.0, 5.0, 10.0, 10.0, 10.0)
#: what is stored of each row, besides the cost terms
SCALARS = ("cost", "fitness", "clearance")
VERDICTS = ("collisions", "ik_converged")


def cases() -> dict:
    """name -> (scenario, number of weight vectors)."""
    from nurbs_env.robots import kr15
    from nurbs_env.scenarios import load, random_scenario
    from nurbs_env.scenarios.random import DIFFICULTIES

    robot = kr15()
    medium_count, medium = DIFFICULTIES["medium"]
    hard_count, hard = DIFFICULTIES["hard"]
    random_a = random_scenario(11, robot, n_obstacles=medium_count, config=medium)
    random_b = random_scenario(12, robot, n_obstacles=hard_count, config=hard)
    topp = dict(time_law="topp", acceleration_limits=ACCELERATIONS)
    return {
        "paper-free": (load("paper-free"), 100),
        "paper-obstacle": (load("paper-obstacle"), 100),
        "random-medium-11": (random_a, 100),
        "random-hard-12-topp": (dataclasses.replace(random_b, **topp), 60),
        "paper-obstacle-topp": (dataclasses.replace(load("paper-obstacle"), **topp), 40),
    }


def weights(n: int, seed: int) -> np.ndarray:
    """(n, 16): the all-ones and all-tens vectors, then uniform draws in [1, 10]."""
    w = np.random.default_rng(seed).uniform(1.0, 10.0, (n, 16))
    w[0], w[1] = 1.0, 10.0
    return w


def _hex(values) -> list[str]:
    return [float(v).hex() for v in np.asarray(values, dtype=np.float64).ravel()]


def stored_cases(stored: dict) -> dict:
    """name -> (scenario, weights (n, 16)) as the golden file stores them (no random generation: the
    scenarios are read back from their TOML)."""
    from nurbs_env.scenarios import loads

    return {name: (loads(case["scenario"], source=f"golden case {name}"),
                   np.array([[float.fromhex(x) for x in row] for row in case["weights"]]))
            for name, case in stored.items()}


def compute(inputs: dict | None = None) -> dict:
    """The golden content for the current code: {case: {"scenario": toml, "weights": [[hex]*16], "terms": {name:
    [hex]}, "cost"/"fitness"/"clearance": [hex], "collisions": [int], "ik_converged": [bool]}}.

    ``inputs``: name -> (scenario, weights) to evaluate (:func:`stored_cases`); by default :func:`cases`, the
    weights drawn by :func:`weights` with the case's position as seed.
    """
    from nurbs_env import PathProblem
    from nurbs_env.scenarios import to_toml

    if inputs is None:
        inputs = {name: (scenario, weights(n, seed)) for seed, (name, (scenario, n)) in enumerate(cases().items())}
    out = {}
    for name, (scenario, w) in inputs.items():
        r = PathProblem(scenario).evaluate(w)
        out[name] = {"scenario": to_toml(scenario), "weights": [_hex(row) for row in w],
                     "terms": {k: _hex(v) for k, v in sorted(r.terms.items())},
                     **{k: _hex(getattr(r, k)) for k in SCALARS},
                     "collisions": [int(c) for c in r.collisions], "ik_converged": [bool(c) for c in r.ik_converged]}
    return out


def digest(content: dict) -> str:
    """SHA-256 of the golden content in a canonical JSON form: what ``GOLDEN_DIGESTS`` registers."""
    return hashlib.sha256(json.dumps(content, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def load() -> dict:
    data = json.loads(GOLDEN.read_text())
    return data


def differences(stored: dict, current: dict, limit: int = 20) -> list[str]:
    """Where ``current`` departs from ``stored``: case, row, field, both values."""
    found = []
    for case in sorted(set(stored) | set(current)):
        if case not in stored or case not in current:
            found.append(f"{case}: only in {'the file' if case in stored else 'the current code'}")
            continue
        a, b = stored[case], current[case]
        fields = [(f"terms.{k}", a["terms"][k], b["terms"].get(k)) for k in a["terms"]]
        fields += [(k, a[k], b[k]) for k in (*SCALARS, *VERDICTS, "weights", "scenario")]
        for field, x, y in fields:
            if x != y:
                rows = [i for i, (p, q) in enumerate(zip(x, y or [])) if p != q] if isinstance(x, list) else []
                where = f"row {rows[0]}: {x[rows[0]]!r} -> {y[rows[0]]!r}" if rows else "differs"
                found.append(f"{case}: {field}: {len(rows)} rows; {where}")
    return found[:limit]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="regenerate the golden file from the current code")
    args = parser.parse_args(argv)
    from nurbs_env.objective_version import OBJECTIVE_VERSION

    current = compute()
    if args.write:
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps({"objective_version": OBJECTIVE_VERSION, "digest": digest(current),
                                      "cases": current}, indent=1, sort_keys=True) + "\n")
        print(f"wrote {GOLDEN} (objective version {OBJECTIVE_VERSION}, digest {digest(current)})")
        return 0
    found = differences(load()["cases"], current)  # the generator too: the scenarios drawn again
    print("\n".join(found) if found else f"the current code reproduces {GOLDEN} bit for bit")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
