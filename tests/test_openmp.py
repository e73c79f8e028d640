"""nurbs_env._openmp: the passive OpenMP wait policy, read by torch's runtime when nurbs_env is imported first."""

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


REPORT = "import os; from nurbs_env._openmp import torch_runtime_policy; print(os.environ.get('OMP_WAIT_POLICY'), '|', torch_runtime_policy())"


def test_nurbs_env_first_makes_torchs_runtime_passive():
    out, err = _run("import nurbs_env, torch; " + REPORT)
    assert _spin_count(err) == 0  # passive: idle threads sleep at once
    assert out.strip() == "PASSIVE | OMP_WAIT_POLICY=PASSIVE"


def test_torch_first_keeps_its_default_and_says_so():
    out, err = _run("import torch, nurbs_env; " + REPORT)
    assert _spin_count(err) > 0
    assert out.strip() == "PASSIVE | default (torch imported before nurbs_env)"  # numba's runtime still passive


@pytest.mark.parametrize("name, value", [("OMP_WAIT_POLICY", "ACTIVE"), ("GOMP_SPINCOUNT", "12345")])
def test_a_users_setting_wins(name, value):
    out, err = _run("import nurbs_env, torch; " + REPORT, **{name: value})
    assert _spin_count(err) > 0
    policy = value if name == "OMP_WAIT_POLICY" else "None"
    assert out.strip() == f"{policy} | {name}={value}"
