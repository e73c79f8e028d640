"""A weight vector's every output is the same bits whatever batch, chunk, order, thread count or CPU code path
computes it (CPU, float64, compiled kernels).

Each check runs :mod:`invariance_probe` in a fresh process. The full probe (batches of 1, 7, 23, 516 and
1,100, a shuffled order, ``max_batch`` chunks, 1 and 2 threads, ScenarioBatch rows, a study record
re-evaluated; paper-free, paper-obstacle and a random scenario with obstacles, under the ``speed`` and
``topp`` time laws) runs under this machine's own settings; a shorter one runs under each setting that
another CPU would choose by itself: torch's scalar kernels (``ATEN_CPU_CAPABILITY=default``), its AVX2
kernels, and MKL's conditional-reproducibility modes. Every process must find its arrangements equal and all
must give the same digests, so a machine of one kind sees what a machine of another kind would compute.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

PROBE = Path(__file__).with_name("invariance_probe.py")

#: environment settings under which the CPU code paths of other machines run on this one
SETTINGS = {
    "ATEN_CPU_CAPABILITY=default": {"ATEN_CPU_CAPABILITY": "default"},
    "ATEN_CPU_CAPABILITY=avx2": {"ATEN_CPU_CAPABILITY": "avx2"},
    "MKL_CBWR=COMPATIBLE": {"MKL_CBWR": "COMPATIBLE"},
    "MKL_CBWR=AVX2": {"MKL_CBWR": "AVX2"},
}
#: variables that would pin a code path for every run (set by a user or a CI); cleared for the reference run
CODE_PATH_VARIABLES = ("ATEN_CPU_CAPABILITY", "MKL_CBWR", "NURBS_ENV_KERNELS")


def _probe(tmp_path: Path, name: str, settings: dict[str, str], *extra: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in CODE_PATH_VARIABLES}
    env.update(settings)
    out = tmp_path / f"{name.replace('=', '_')}.json"
    proc = subprocess.run([sys.executable, str(PROBE), str(out), *extra], env=env, capture_output=True, text=True,
                          timeout=1200)
    assert out.is_file(), f"the probe under {name} wrote nothing (exit {proc.returncode}):\n{proc.stderr[-3000:]}"
    result = json.loads(out.read_text())
    assert not result["failures"], f"under {name}:\n" + "\n".join(result["failures"][:20])
    assert proc.returncode == 0, proc.stderr[-3000:]
    return result["digests"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict:
    return _probe(tmp_path_factory.mktemp("invariance"), "this machine", {})


def test_every_arrangement_gives_a_row_the_same_bits(reference):
    """The full probe under this machine's own settings: batch sizes, order, chunks, threads, ScenarioBatch,
    a study record (the probe itself compares; here its cases are checked to have run)."""
    assert {"paper-free", "paper-obstacle", "random-3", "paper-obstacle-topp", "random-3-topp"} <= set(reference)
    assert len(reference["paper-obstacle"]) == 1100
    assert any(k.startswith("ScenarioBatch/") for k in reference) and "study/paper-obstacle" in reference
    # the probed rows are not all alike: the digests would not notice a constant output
    assert len(set(reference["paper-obstacle"])) == 1100


@pytest.mark.parametrize("name", list(SETTINGS))
def test_other_cpu_code_paths_give_the_same_bits(reference, tmp_path, name):
    got = _probe(tmp_path, name, SETTINGS[name], "--quick")
    for case, digests in got.items():
        mine = reference[case][: len(digests)]
        differing = [i for i, (a, b) in enumerate(zip(digests, mine)) if a != b]
        assert not differing, f"{case} under {name}: rows {differing[:10]} differ from this machine's default"
