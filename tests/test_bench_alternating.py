"""``python -m nurbs_env.benchmarks.alternating``: two checkouts timed in alternating blocks (figures only, no
timing asserted); each worker imports its own checkout; bad options and broken checkouts get clear errors."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from nurbs_env.benchmarks import alternating

ROOT = Path(__file__).resolve().parents[1]


def test_a_pair_of_workers_gives_one_ratio_per_configuration():
    ratios = alternating.run_pair(ROOT, ROOT, [("paper-free", 1), ("paper-obstacle", 2)], blocks=2,
                                  block_seconds=0.001)
    assert list(ratios) == ["paper-free/1", "paper-obstacle/2"]
    assert all(math.isfinite(r) and r > 0 for r in ratios.values())


def test_each_worker_imports_its_own_checkout(tmp_path):
    """A checkout whose package cannot import stops its worker, although this process imports the package
    fine: the worker reads the checkout it was given, not the installed package."""
    (tmp_path / "nurbs_env").mkdir()
    (tmp_path / "nurbs_env" / "__init__.py").write_text("raise ImportError('a broken checkout')\n")
    with pytest.raises(RuntimeError, match="did not start"):
        alternating.run_pair(tmp_path, ROOT, [("paper-free", 1)], blocks=1, block_seconds=0.001)


@pytest.mark.parametrize("argv, message", [
    (["/no/such/checkout"], "not a nurbs-env checkout"),
    ([str(ROOT), "--pairs", "0"], "--pairs must be >= 1"),
    ([str(ROOT), "--configs", "paper-free"], "SCENARIO/BATCH"),
    ([str(ROOT), "--block-seconds", "0"], "--block-seconds must be > 0"),
])
def test_bad_options_exit_2_naming_them(argv, message, capsys):
    with pytest.raises(SystemExit) as stop:
        alternating.main(argv)
    assert stop.value.code == 2
    assert message in capsys.readouterr().err
