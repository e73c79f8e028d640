"""Registry, entry-point plug-ins, "did you mean", lazy optional imports."""

from __future__ import annotations

import ast
import importlib.metadata
import pathlib
import subprocess
import sys
import types

import numpy as np
import pytest

import optimizers
from optimizers import registry
from optimizers.functions import sphere
from optimizers.random_search import RandomSearch

PACKAGE = pathlib.Path(optimizers.__file__).parent


def test_builtin_names():
    assert set(optimizers.names()) >= {"pso", "pso-w", "pso-c", "pso-wc", "cma", "random",
                                        "sb3-ppo", "sb3-sac", "sb3-td3"}


@pytest.mark.parametrize("typo, suggestion", [("pso-cw", "pso-wc"), ("PSO-C", "pso-c"),
                                              ("cmaes", "cma"), ("sb3-ddpg", "sb3-")])
def test_unknown_name_did_you_mean(typo, suggestion):
    with pytest.raises(ValueError, match=f"unknown optimizer '{typo}'. Did you mean .*'{suggestion}"):
        optimizers.make(typo, dim=2, bounds=(0, 1))


def test_unknown_option_is_a_value_error():
    with pytest.raises(ValueError, match="invalid option.*'random'"):
        optimizers.make("random", dim=2, bounds=(0, 1), sigma0=0.3)


def test_register_and_overwrite(monkeypatch):
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))

    @optimizers.register("my-random")
    def factory(dim, bounds, popsize=20, seed=None):
        return RandomSearch(dim, bounds, popsize, seed)

    opt = optimizers.make("my-random", dim=2, bounds=(0, 1), popsize=4, seed=0)
    assert "my-random" in optimizers.names() and isinstance(opt, RandomSearch)
    with pytest.raises(ValueError, match="already registered"):
        optimizers.register("my-random", factory)
    optimizers.register("my-random", "optimizers.pso:pso_c", overwrite=True)
    assert optimizers.make("my-random", dim=2, bounds=(0, 1)).rule == "constriction"
    with pytest.raises(ValueError, match="factory must be"):
        optimizers.register("bad", 42)
    optimizers.register("broken", lambda **kw: object())
    with pytest.raises(ValueError, match="neither ask/tell nor run"):
        optimizers.make("broken", dim=2, bounds=(0, 1))


def _fake_entry_points(monkeypatch, *eps):
    real = importlib.metadata.entry_points

    def entry_points(**kw):
        if kw.get("group") == registry.ENTRY_POINT_GROUP:
            return importlib.metadata.EntryPoints(eps)
        return real(**kw)

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)


def test_entry_point_plugin(monkeypatch):
    plugin = types.ModuleType("fake_nurbs_plugin")

    class HalfRandom(RandomSearch):
        """A plug-in optimiser: random search in the lower half of the box."""

        def _ask(self):
            return self.lower + 0.5 * (self.upper - self.lower) * self.rng.random((self.popsize, self.dim))

    plugin.HalfRandom = HalfRandom
    plugin.not_callable = 3
    monkeypatch.setitem(sys.modules, "fake_nurbs_plugin", plugin)
    group = registry.ENTRY_POINT_GROUP
    assert group == "nurbs_env.optimizers"
    _fake_entry_points(
        monkeypatch,
        importlib.metadata.EntryPoint("half-random", "fake_nurbs_plugin:HalfRandom", group),
        importlib.metadata.EntryPoint("not-callable", "fake_nurbs_plugin:not_callable", group),
        importlib.metadata.EntryPoint("pso", "fake_nurbs_plugin:HalfRandom", group),  # shadowed
    )
    assert "half-random" in optimizers.names()
    opt = optimizers.make("half-random", dim=3, bounds=(0, 2), popsize=5, seed=0)
    assert type(opt).__name__ == "HalfRandom"
    res = optimizers.minimize(sphere, opt, budget=50)
    assert res.evaluations == 50 and np.all(res.x_best <= 1.0)
    assert optimizers.make("pso", dim=2, bounds=(0, 1)).rule == "standard"  # built-in wins
    with pytest.raises(ValueError, match="not callable"):
        optimizers.make("not-callable", dim=2, bounds=(0, 1))
    with pytest.raises(ValueError, match="Did you mean 'half-random'"):
        optimizers.make("half-randm", dim=2, bounds=(0, 1))


def test_import_is_light_and_independent_of_nurbs_env():
    code = ("import sys, optimizers; "
            "print(sorted(m for m in ('cma', 'stable_baselines3', 'matplotlib', 'torch', "
            "'nurbs_env', 'gymnasium') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=PACKAGE.parent, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
    for path in PACKAGE.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mods = [node.module or ""]
            else:
                continue
            assert not any(m.split(".")[0] == "nurbs_env" for m in mods), (path, mods)


@pytest.mark.parametrize("name, module, extra", [
    ("cma", "cma", "cma"), ("cma-ipop", "cma", "cma"), ("cma-bipop", "cma", "cma"), ("sb3-ppo", "stable_baselines3", "sb3"), ("sb3-td3", "stable_baselines3", "sb3"),
])
def test_missing_extra_names_what_to_install(monkeypatch, name, module, extra):
    monkeypatch.setitem(sys.modules, module, None)  # makes `import module` raise ImportError
    with pytest.raises(ImportError, match=rf"pip install nurbs-env\[{extra}\]"):
        optimizers.make(name, dim=2, bounds=(0, 1))
