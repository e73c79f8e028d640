"""``nurbs-env bench optimizers``: the optimisers' per-iteration overhead (ask + tell), beside pyswarms.

The measurement lives in :mod:`optimizers.bench` (``optimizers`` does not import ``nurbs_env``);
this module registers it with the same options and turns its figures into headlines.
"""

from __future__ import annotations

import argparse

from optimizers import bench

from .harness import Headline, headline

HELP = "optimiser overhead per iteration (ask + tell), beside pyswarms"

add_arguments = bench.add_arguments


def run(args: argparse.Namespace) -> list[Headline]:
    """Print :func:`optimizers.bench.run`'s table; each optimiser's ask + tell time against the target."""
    return [headline("optimizers", f"{name}: ask + tell per iteration", us, "us",
                     at_most=None if name == "pyswarms" else bench.TARGET_US)
            for name, us in bench.run(args)]
