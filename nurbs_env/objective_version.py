"""The objective's version: which function of the weights :meth:`nurbs_env.PathProblem.evaluate` computes.

:data:`OBJECTIVE_VERSION` moves whenever any output of ``evaluate`` changes for some input (a cost term,
the fitness, a verdict, the clearance, a ``details`` field), whatever the reason: a modelling change, a
fix, a new default, or arithmetic that rounds differently. The package version says which code is
installed; the objective version says whether two results are comparable. Studies, the random-pool cache
and archives record it and refuse results of another version.

The repository's golden file (``tests/golden/objective.json``: fixed weight vectors on the paper scenarios
and seeded random ones, with their cost terms, verdicts and clearance as exact values) pins each version:
:data:`GOLDEN_DIGESTS` holds the digest of the golden content of every version, and the test suite checks
that the current code reproduces the file bit for bit and that the file's digest is the current version's.
A change of the objective thus fails until the file is regenerated (``python tests/golden.py --write``),
the version moved and the new digest registered here, with a CHANGELOG entry saying what moved.

Versions:
    0: the objective of package version 0.1.0 (the ``-v0`` environments); its values depend on the batch
       a row is evaluated in and on the CPU's code paths, so they have no golden file.
    1: the same model with arithmetic in a fixed order: a row's outputs are the same bits in any batch,
       chunk, thread count and x86-64 CPU (CPU, float64, compiled kernels). Costs moved from version 0 by
       rounding only (relative differences of order 1e-10 and below).
    2: every via point is a point of the path the cost terms are summed over (the refined joint path, and
       the iterative IK's points), so the fitness bound holds for every scenario and every number of
       samples. Unchanged where every via point was already on that path (both paper scenarios, whose via
       points are all wrist-singular); elsewhere the lengths, joint travel and time grow slightly (on the
       golden random scenarios costs moved by at most 1.4e-4 relative; no verdict changed).
"""

from __future__ import annotations

__all__ = ["GOLDEN_DIGESTS", "OBJECTIVE_VERSION", "check_objective_version", "load_versioned_json"]

#: the version of the objective this code computes
OBJECTIVE_VERSION: int = 2

#: version -> SHA-256 of its golden content (``tests/golden.py``'s ``digest``); append-only
GOLDEN_DIGESTS: dict[int, str] = {
    1: "e43cd6a21c50d0423dd34d6d7083371bc07b73a269fdb8ef3247442992e11ce0",
    2: "c6efc8b9b5f003c0fb1a84969b13b2fea28880ac8fef5ba0e0b734716b8f2f13",
}


def check_objective_version(found, what: str) -> None:
    """Raise ``ValueError`` unless ``found`` (a stored objective version, None where none was stored) is
    :data:`OBJECTIVE_VERSION`; ``what`` names the stored thing in the message (e.g. ``"the study in runs/"``).
    """
    if found != OBJECTIVE_VERSION:
        stored = "no objective version (written before versions were recorded)" if found is None \
            else f"objective version {found!r}"
        raise ValueError(f"{what} holds {stored}; this nurbs-env computes objective version {OBJECTIVE_VERSION}: "
                         f"results of different objectives are not comparable")


def load_versioned_json(path, what: str, remedy: str) -> dict:
    """The JSON object in ``path`` (``{}`` where the file does not exist), refused with ``ValueError`` in one
    line unless its ``objective_version`` is :data:`OBJECTIVE_VERSION`; ``what`` names the data in the message
    and ``remedy`` says how to redo it (e.g. ``"recompute them with `nurbs-env reference SUITE`"``)."""
    import json
    from pathlib import Path

    path = Path(path)
    if not path.exists():
        return {}
    data = json.loads(path.read_text(encoding="utf-8"))
    try:
        check_objective_version(data.get("objective_version"), f"{what} in {path}")
    except ValueError as e:
        raise ValueError(f"{e}; {remedy}") from None
    return data
