"""nurbs_env._openmp: the bounded OpenMP spin, read by torch's runtime when nurbs_env is imported first."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

_CLEAN = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}


def _run(code: str, **env: str) -> tuple[str, str]:
    """(stdout, stderr) of ``code`` in a fresh interpreter whose OpenMP runtimes print their settings."""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env={**_CLEAN, "OMP_DISPLAY_ENV": "VERBOSE", **env}, check=True)
    return done.stdout, done.stderr


def _spin_count(stderr: str) -> int:
    found = re.findall(r"GOMP_SPINCOUNT = '(\d+)'", stderr)
    if not found:
        pytest.skip("torch's OpenMP runtime is not GNU OpenMP (no GOMP_SPINCOUNT in OMP_DISPLAY_ENV)")
    return int(found[0])


REPORT = "import os; from nurbs_env._openmp import torch_runtime_policy; print(os.environ.get('OMP_WAIT_POLICY'), os.environ.get('GOMP_SPINCOUNT'), '|', torch_runtime_policy())"


def test_nurbs_env_first_bounds_torchs_spinning():
    from nurbs_env._openmp import SPIN_COUNT

    out, err = _run("import nurbs_env, torch; " + REPORT)
    assert _spin_count(err) == SPIN_COUNT < 300_000  # GNU OpenMP's default
    assert out.strip() == f"None {SPIN_COUNT} | GOMP_SPINCOUNT={SPIN_COUNT}"


def test_torch_first_keeps_its_default_and_says_so():
    out, err = _run("import torch, nurbs_env; " + REPORT)
    from nurbs_env._openmp import SPIN_COUNT

    assert _spin_count(err) == 300_000
    assert out.strip() == f"None {SPIN_COUNT} | default (torch imported before nurbs_env)"  # numba's still bounded


@pytest.mark.parametrize("name, value", [("OMP_WAIT_POLICY", "ACTIVE"), ("GOMP_SPINCOUNT", "12345")])
def test_a_users_setting_wins(name, value):
    out, err = _run("import nurbs_env, torch; " + REPORT, **{name: value})
    assert _spin_count(err) == (30_000_000_000 if name == "OMP_WAIT_POLICY" else 12345)  # ACTIVE: spin for good
    policy, spin = (value, "None") if name == "OMP_WAIT_POLICY" else ("None", value)
    assert out.strip() == f"{policy} {spin} | {name}={value}"
