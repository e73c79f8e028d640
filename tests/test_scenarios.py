"""nurbs_env.scenarios: built-ins, TOML round trip, validation errors (field and file named), random generator."""

from __future__ import annotations

import dataclasses
import math
import textwrap

import numpy as np
import pytest
import torch

from nurbs_env import scenarios
from nurbs_env.collision import ArmObstacleModel, segment_cylinder_distance
from nurbs_env.robots.kr15 import PAPER_VIA_JOINTS as KR15_VIA
from nurbs_env.scenarios import IKSettings, RandomScenarioConfig, Scenario, ScenarioError, random_scenario

PI = math.pi
PAPER_VIA_JOINTS = [list(q) for q in KR15_VIA]  # Section 4, pinned by hand in test_kr15_tables.py
GOOD = """\
name = "case"
via_joints = [[0, -1.5, 0, 0, 0, 0], [0.5, -1.0, 0.2, 0, 0.3, 0]]
"""


# ---------------------------------------------------------------- built-ins


def test_builtin_names_and_descriptions():
    assert scenarios.names() == ["paper-free", "paper-obstacle"]
    desc = scenarios.describe()
    assert list(desc) == scenarios.names()
    for name, line in desc.items():
        assert line and "\n" not in line
        assert scenarios.load(name).name == name  # file stem = name


def test_builtins_hold_the_paper_via_points():
    free, obst = scenarios.load("paper-free"), scenarios.load("paper-obstacle")
    for s in (free, obst):
        assert s.via_poses is None and s.n_via == 7
        np.testing.assert_allclose(np.array(s.via_joints), PAPER_VIA_JOINTS, rtol=0, atol=1e-15)
        assert (s.n_samples, s.weight_bounds, s.link_radius) == (100, (1.0, 10.0), 0.08)
        assert s.tangents is None and s.end_curvatures is None and s.velocity_limits is None
    assert free.obstacles == () and free.obstacle_array().shape == (0, 5)
    assert obst.obstacles == ((1.15, 0.0, 0.06, -0.6, 0.25),)


def test_paper_obstacle_crosses_the_chord_between_via_points_3_and_4():
    from nurbs_env.robots import kr15

    s = scenarios.load("paper-obstacle")
    robot = kr15()
    q = torch.tensor(s.via_joints, dtype=torch.float64)  # (7, 6)
    origins = robot.joint_origins(q)  # (7, 7, 3)
    p = origins[:, -1, :]
    cyl = torch.tensor(s.obstacles, dtype=torch.float64)
    chords = segment_cylinder_distance(p[:-1], p[1:], cyl)[:, 0]  # (6,)
    assert chords[3] < 0 and (chords[[0, 1, 2, 4, 5]] > 0).all()
    arm = ArmObstacleModel.build(robot, cyl, s.link_radius)
    assert (arm.configuration_clearance(q) > 0).all()  # every via point is free


# ---------------------------------------------------------------- round trip


def full_scenario() -> Scenario:
    rng = np.random.default_rng(0)
    poses = rng.normal(size=(5, 7))
    poses[:, 3:] /= np.linalg.norm(poses[:, 3:], axis=1, keepdims=True)
    return Scenario(
        name='odd "name" \\ ü',
        description="line one\nline two\twith a tab",
        via_poses=poses,
        tangents=rng.normal(size=(5, 7)),
        end_curvatures=rng.normal(size=(2, 7)),
        obstacles=[[1.0, 0.1, 0.05, -0.2, 0.3], [0.2, -0.7, 0.1, 0.0, 0.0]],
        n_samples=57,
        weight_bounds=(0.5, 3.0),
        link_radius=0.0,
        ik=IKSettings(method="iterative", max_iterations=7, pos_tol=1e-7, rot_tol=3e-6, damping=2e-3, jump_threshold=0.4),
        velocity_limits=rng.uniform(1, 3, 6),
        acceleration_limits=rng.uniform(5, 9, 6),
    )


@pytest.mark.parametrize("make", [full_scenario, lambda: scenarios.load("paper-free"), lambda: scenarios.load("paper-obstacle")])
def test_toml_round_trip(make, tmp_path):
    s = make()
    text = scenarios.to_toml(s)
    assert scenarios.loads(text) == s
    path = tmp_path / "written.toml"
    path.write_text(text, encoding="utf-8")
    assert scenarios.load(path) == s and scenarios.load(str(path)) == s


def test_scenario_is_frozen_hashable_and_revalidated():
    s = scenarios.load("paper-obstacle")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.n_samples = 3
    assert hash(s) == hash(scenarios.load("paper-obstacle"))
    assert dataclasses.replace(s, n_samples=200).n_samples == 200
    with pytest.raises(ScenarioError, match="n_samples"):
        dataclasses.replace(s, n_samples=1)


def test_arrays_are_stored_as_tuples_and_quaternions_normalised():
    q = np.array([[0.0, -1.5, 0, 0, 0, 0], [0.5, -1.0, 0.2, 0, 0.3, 0]])
    s = Scenario(name="x", via_joints=q, obstacles=np.zeros((0, 5)))
    assert s.via_joints == tuple(map(tuple, q.tolist())) and s.obstacles == ()
    p = Scenario(name="p", via_poses=[[1, 0, 0, 0.7071, 0.7071, 0, 0], [0, 1, 0, 1, 0, 0, 0]])
    assert math.isclose(np.linalg.norm(p.via_poses[0][3:]), 1.0, abs_tol=1e-15)
    assert p.via_poses[1] == (0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0)


def test_angle_unit_degrees_and_defaults(tmp_path):
    path = tmp_path / "my-scenario.toml"
    path.write_text(textwrap.dedent("""\
        angle_unit = "deg"
        via_joints = [[0, -90, 0, 0, 0, 0], [60, -60, -15, 0, 0, 0]]
        velocity_limits = [180, 180, 180, 360, 360, 360]
        [ik]
        jump_threshold = 0.5
        """))
    s = scenarios.load(path)
    assert s.name == "my-scenario"  # default name: the file stem
    np.testing.assert_allclose(s.via_joints[1], PAPER_VIA_JOINTS[1], atol=1e-15)
    np.testing.assert_allclose(s.velocity_limits, [PI] * 3 + [2 * PI] * 3, rtol=1e-15)
    assert s.ik == IKSettings(jump_threshold=0.5)  # [ik] stays in rad, other keys default
    assert (s.n_samples, s.obstacles) == (100, ())


def test_load_passes_a_scenario_through():
    s = scenarios.load("paper-free")
    assert scenarios.load(s) is s


# ---------------------------------------------------------------- errors


def test_unknown_name_lists_builtins_with_did_you_mean():
    with pytest.raises(ValueError, match="did you mean 'paper-obstacle'") as info:
        scenarios.load("paper-obstcle")
    assert "paper-free" in str(info.value) and "paper-obstacle" in str(info.value)
    with pytest.raises(ValueError, match="does not exist"):
        scenarios.load("no/such/file.toml")
    with pytest.raises(ValueError, match="must be a Scenario"):
        scenarios.load(3)


BAD_FILES = [  # (TOML text, field named in the error, extra text expected)
    ("name = 'x'\nvia_joints = [[0, 0", "(file)", "not valid TOML"),
    (GOOD + "obstacle = []\n", "obstacle", "did you mean 'obstacles'"),
    (GOOD + "n_sample = 3\n", "n_sample", "did you mean 'n_samples'"),
    (GOOD + "[ik]\ndampng = 0.1\n", "ik.dampng", "did you mean 'damping'"),
    (GOOD + "[[obstacles]]\nx = 1\ny = 0\nraduis = 0.1\nz_min = 0\nz_max = 1\n", "obstacles[0].raduis", "did you mean 'radius'"),
    (GOOD + "[[obstacles]]\nx = 1\ny = 0\nradius = 0.1\nz_min = 0\n", "obstacles[0].z_max", "missing"),
    (GOOD + "[[obstacles]]\nx = 1\ny = 0\nradius = -0.1\nz_min = 0\nz_max = 1\n", "obstacles[0].radius", "> 0"),
    (GOOD + "[[obstacles]]\nx = 1\ny = 0\nradius = 0\nz_min = 0\nz_max = 1\n", "obstacles[0].radius", "> 0"),
    (GOOD + "[[obstacles]]\nx = 1\ny = 0\nradius = 0.1\nz_min = 2\nz_max = 1\n", "obstacles[0].z_min", "z_max"),
    (GOOD + "[[obstacles]]\nx = 1\ny = 0\nradius = 0.1\nz_min = 0\nz_max = 1\n[[obstacles]]\nx = nan\ny = 0\nradius = 0.1\nz_min = 0\nz_max = 1\n",
     "obstacles[1].x", "finite"),
    (GOOD + "[[obstacles]]\nx = 1\ny = 'a'\nradius = 0.1\nz_min = 0\nz_max = 1\n", "obstacles[0].y", "number"),
    (GOOD + "obstacles = 5\n", "obstacles", "array of tables"),
    (GOOD + "obstacles = [1, 2]\n", "obstacles[0]", "table"),
    ("via_joints = [[0, 0, 0, 0, 0, 0], [1, inf, 0, 0, 0, 0]]\n", "via_joints[1][1]", "finite"),
    ("via_joints = [[0, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0]]\n", "via_joints[1]", "6 numbers"),
    ("via_joints = [[0, 0, 0, 0, 0, 0]]\n", "via_joints", "at least 2"),
    ("via_joints = 'abc'\n", "via_joints", "rows"),
    ("via_joints = [[0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0, 0]]\n", "via_joints[1]", "repeats"),
    ("n_samples = 10\n", "via_joints", "neither"),
    (GOOD + "via_poses = [[0, 0, 0, 1, 0, 0, 0], [1, 0, 0, 1, 0, 0, 0]]\n", "via_joints", "both"),
    ("via_poses = [[0, 0, 0, 1, 0, 0, 0], [1, 0, 0, 0.5, 0, 0, 0]]\n", "via_poses[1]", "unit norm"),
    ("via_poses = [[0, 0, 0, 1, 0, 0], [1, 0, 0, 1, 0, 0, 0]]\n", "via_poses[0]", "7 numbers"),
    ("via_poses = [[0, 0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 1, 0, 0]]\n", "via_poses[1]", "position"),
    (GOOD + "tangents = [[0, 0, 0, 0, 0, 0, 0]]\n", "tangents", "2 rows"),
    (GOOD + "tangents = [[0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0]]\n", "tangents[1]", "7 numbers"),
    (GOOD + "end_curvatures = [[0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0, 0]]\n", "end_curvatures", "2 rows"),
    (GOOD + "n_samples = 1\n", "n_samples", "in [3, 100,000]"),
    # two samples would skip the via points (fitness above its bound); 1e7 would allocate 7.9 GB
    (GOOD + "n_samples = 2\n", "n_samples", "in [3, 100,000]; got 2"),
    (GOOD + "n_samples = 10000000\n", "n_samples", "in [3, 100,000]; got 10000000"),
    (GOOD + "n_samples = 100000000000000000\n", "n_samples", "in [3, 100,000]"),
    (GOOD + "weight_bounds = [1e-300, 1e300]\n", "weight_bounds", "inside [1e-100, 1e+100]"),
    (GOOD + "weight_bounds = [1e-6, 1e6]\n", "weight_bounds", "upper / lower <= 1e+10"),
    (GOOD + "[[obstacles]]\nx = 1e308\ny = 0\nradius = 0.1\nz_min = 0\nz_max = 1\n", "obstacles[0].x", "<= 100 [m]"),
    (GOOD + "[[obstacles]]\nx = 1\ny = 0\nradius = 1e3\nz_min = 0\nz_max = 1\n", "obstacles[0].radius", "<= 100 [m]"),
    (GOOD + "[[obstacles]]\nx = 1\ny = 0\nradius = 0.1\nz_min = -1e30\nz_max = 1\n", "obstacles[0].z_min", ">= -100 [m]"),
    (GOOD + "link_radius = 1e6\n", "link_radius", "<= 100 [m]"),
    (GOOD + "n_samples = 10.5\n", "n_samples", "integer"),
    (GOOD + "n_samples = true\n", "n_samples", "integer"),
    (GOOD + "weight_bounds = [10, 1]\n", "weight_bounds", "0 < lower < upper"),
    (GOOD + "weight_bounds = [0, 10]\n", "weight_bounds", "0 < lower < upper"),
    (GOOD + "weight_bounds = [1]\n", "weight_bounds", "2 numbers"),
    (GOOD + "weight_bounds = [1, nan]\n", "weight_bounds[1]", "finite"),
    (GOOD + "link_radius = -0.1\n", "link_radius", ">= 0"),
    (GOOD + "link_radius = 'big'\n", "link_radius", "number"),
    (GOOD + "collision_substeps = 4\n", "collision_substeps", "was removed: collisions between samples are certified"),
    (GOOD + "velocity_limits = [1, 1, 1, 1, 1]\n", "velocity_limits", "6 numbers"),
    (GOOD + "velocity_limits = [1, 1, -1, 1, 1, 1]\n", "velocity_limits[2]", "> 0"),
    (GOOD + "acceleration_limits = [0, 1, 1, 1, 1, 1]\n", "acceleration_limits[0]", "> 0"),
    (GOOD + "angle_unit = 'degrees'\n", "angle_unit", "did you mean 'deg'"),
    (GOOD + "angle_unit = ['deg']\n", "angle_unit", "must be"),
    ("angle_unit = 'deg'\nvia_joints = [[0, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0]]\n", "via_joints[1]", "6 numbers"),
    (GOOD + "ik = 3\n", "ik", "table"),
    (GOOD + "[ik]\nmax_iterations = 0\n", "ik.max_iterations", "in [1, 1,000]"),
    (GOOD + "[ik]\nmax_iterations = 1_000_000_000\n", "ik.max_iterations", "got 1000000000"),
    (GOOD + "[ik]\npos_tol = -1e-5\n", "ik.pos_tol", ">= 1e-10"),
    (GOOD + "[ik]\npos_tol = 1e-300\n", "ik.pos_tol", "got 1e-300"),
    (GOOD + "[ik]\nrot_tol = 0\n", "ik.rot_tol", ">= 1e-10"),
    (GOOD + "[ik]\ndamping = nan\n", "ik.damping", "finite"),
    (GOOD + "[ik]\ndamping = 0.0\n", "ik.damping", "> 0"),
    (GOOD + "[ik]\njump_threshold = 0\n", "ik.jump_threshold", "> 0"),
    (GOOD + "[ik]\nmethod = 'analytical'\n", "ik.method", "'analytic'"),
    ("name = ''\nvia_joints = [[0, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0, 0]]\n", "name", "non-empty"),
    ("name = 5\nvia_joints = [[0, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0, 0]]\n", "name", "string"),
    (GOOD + "description = 3\n", "description", "string"),
]


@pytest.mark.parametrize(("text", "field", "extra"), BAD_FILES, ids=[f"{i:02d}-{c[1]}" for i, c in enumerate(BAD_FILES)])
def test_malformed_file_names_field_and_file(tmp_path, text, field, extra):
    path = tmp_path / "bad-scenario.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        scenarios.load(path)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.field == field and err.source == str(path)
    message = str(err)
    assert str(path) in message and field in message and extra in message, message


def test_unreadable_file_names_the_file(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"\xff\xfe\x00name")
    with pytest.raises(ValueError, match="binary.toml"):
        scenarios.load(path)


def test_programmatic_errors_name_the_field():
    with pytest.raises(ScenarioError, match=r"^obstacles\[0\]\.radius must be > 0"):
        Scenario(name="x", via_joints=PAPER_VIA_JOINTS, obstacles=[[0, 0, -1, 0, 1]])
    with pytest.raises(ScenarioError, match="ik"):
        Scenario(name="x", via_joints=PAPER_VIA_JOINTS, ik={"damping": 1.0})


# ---------------------------------------------------------------- random generator


@pytest.fixture(scope="module")
def robot():
    from nurbs_env.robots import kr15

    return kr15()


@pytest.fixture(scope="module")
def random_batch(robot):
    return [random_scenario(seed, robot, n_obstacles=(1, 2)) for seed in range(3)]


def test_random_same_seed_same_scenario(robot, random_batch):
    assert random_scenario(2, robot, n_obstacles=(1, 2)) == random_batch[2]  # the witness too
    gen_a, gen_b = np.random.default_rng(11), np.random.default_rng(11)
    assert random_scenario(gen_a, robot, n_obstacles=0) == random_scenario(gen_b, robot, n_obstacles=0)
    assert len({s.via_joints for s in random_batch}) == len(random_batch)  # different seeds differ
    assert random_batch[0].name == "random-0" and random_scenario(gen_a, robot, n_obstacles=0).name == "random"


def test_random_via_points_inside_limits_and_spaced(robot, random_batch):
    cfg = RandomScenarioConfig()
    limits = robot.joint_limits.numpy()
    for s in random_batch:
        q = np.array(s.via_joints)  # (7, 6)
        assert q.shape == (7, 6)
        assert (q >= limits[0]).all() and (q <= limits[1]).all()
        assert (np.abs(q[:, 4]) >= cfg.wrist_margin).all() and len(set(np.sign(q[:, 4]))) == 1
        assert (np.abs(np.diff(q, axis=0)) <= np.array(cfg.joint_step)).all()
        p = robot.joint_origins(torch.tensor(q))[:, -1, :].numpy()  # (7, 3)
        step = np.linalg.norm(np.diff(p, axis=0), axis=1)
        assert (step >= cfg.step[0]).all() and (step <= cfg.step[1]).all()
        rho = np.hypot(p[:, 0], p[:, 1])
        assert (rho >= cfg.reach[0]).all() and (rho <= cfg.reach[1]).all()
        assert scenarios.loads(scenarios.to_toml(s)) == s


def test_random_witness_is_feasible_and_every_obstacle_blocks_the_all_equal_path(robot, random_batch):
    from nurbs_env.problem import PathProblem

    for s in random_batch:
        assert 1 <= len(s.obstacles) <= 2 and s.witness is not None and len(s.witness) == 16
        problem = PathProblem(s, robot=robot)
        lo, hi = problem.bounds
        witness = np.asarray(s.witness)
        assert ((witness >= lo) & (witness <= hi)).all()
        result = problem.evaluate(np.vstack([witness, np.full(16, 3.0)]))  # the witness, all-equal weights
        assert int(result.collisions[0]) == 0 and bool(result.ik_converged[0])
        assert result.clearance[0] >= 0.0
        assert int(result.collisions[1]) > 0
        for obstacle in s.obstacles:  # each obstacle alone blocks the all-equal path
            alone = PathProblem(dataclasses.replace(s, obstacles=(obstacle,)), robot=robot)
            assert int(alone.evaluate(np.full(16, 7.5)).collisions[0]) > 0
        q = torch.tensor(s.via_joints, dtype=torch.float64)
        cyl = torch.tensor(s.obstacles, dtype=torch.float64)  # the via configurations are clear of every obstacle
        clr = ArmObstacleModel.build(robot, cyl, s.link_radius).configuration_clearance(q)
        assert (clr > 0).all()


def test_random_obstacle_free_scenario_has_a_witness_too(robot):
    from nurbs_env.problem import PathProblem

    s = random_scenario(4, robot, n_obstacles=0)
    result = PathProblem(s, robot=robot).evaluate(np.asarray(s.witness))
    assert s.obstacles == () and int(result.collisions[0]) == 0 and bool(result.ik_converged[0])


def test_scenario_witness_is_validated():
    s = scenarios.loads(GOOD)  # K = 2: 6 weights
    assert dataclasses.replace(s, witness=[1.0, 2, 3, 4, 5, 6]).witness == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    with pytest.raises(ScenarioError, match=r"witness must have 6 numbers"):
        dataclasses.replace(s, witness=[1.0] * 5)
    with pytest.raises(ScenarioError, match=r"witness must lie in weight_bounds"):
        dataclasses.replace(s, witness=[1.0] * 5 + [11.0])
    text = scenarios.to_toml(dataclasses.replace(s, witness=[1.5] * 6))
    assert "witness = [1.5" in text and scenarios.loads(text).witness == (1.5,) * 6


def test_random_counts_settings_and_errors(robot):
    s = random_scenario(5, robot, n_via=4, n_obstacles=0, n_samples=50, ik=IKSettings(max_iterations=20))
    assert s.n_via == 4 and s.obstacles == () and s.n_samples == 50 and s.ik.max_iterations == 20
    assert len(random_scenario(2, robot, n_via=5, n_obstacles=3).obstacles) == 3
    with pytest.raises(ValueError, match="rng"):
        random_scenario(None, robot)
    with pytest.raises(ValueError, match="n_via"):
        random_scenario(0, robot, n_via=1)
    with pytest.raises(ValueError, match="depth"):
        RandomScenarioConfig(depth=(0.0, 0.02))
    with pytest.raises(ValueError, match="joint_step"):
        RandomScenarioConfig(joint_step=(1.0, 1.0))
    with pytest.raises(ValueError, match="no via point 1"):
        random_scenario(0, robot, config=RandomScenarioConfig(step=(5.0, 6.0), max_rounds=2))


# ---------------------------------------------------------------- the random pool's disk cache


def _pool_files(root):
    return sorted(root.rglob("seed-*.toml"))


def test_a_pool_cache_file_that_was_altered_is_refused_and_generated_again(tmp_path, monkeypatch):
    from nurbs_env.robots import kr15

    monkeypatch.setenv("NURBS_ENV_CACHE_DIR", str(tmp_path / "cache"))
    robot = kr15()
    first = scenarios.random_pool(1, seed=1, robot=robot, n_obstacles=0, progress=False)
    (path,) = _pool_files(tmp_path)
    text = path.read_text()
    assert text.startswith("# sha256 ") and scenarios.loads(text.partition("\n")[2]) == first[0]
    assert path.parent.stat().st_mode & 0o777 == 0o700  # made private
    tampered = text.replace("link_radius = ", "link_radius = 1", 1)  # the checksum line left as it was
    path.write_text(tampered)
    with pytest.warns(RuntimeWarning, match=r"does not match its checksum.*generated again"):
        again = scenarios.random_pool(1, seed=1, robot=robot, n_obstacles=0, progress=False)
    assert again == first and path.read_text() == text  # the generated scenario, stored anew


@pytest.mark.skipif(not hasattr(__import__("os"), "getuid"), reason="POSIX owners and modes")
def test_a_pool_cache_folder_others_can_write_is_refused(tmp_path, monkeypatch):
    """Another user pre-creates the cache folder world-writable and plants a scenario file with a valid checksum:
    the folder is refused with a warning, the planted scenario is not returned and nothing is written there."""
    import hashlib

    from nurbs_env.robots import kr15
    from nurbs_env.scenarios import pool

    shared = tmp_path / "shared"
    monkeypatch.setenv("NURBS_ENV_CACHE_DIR", str(shared))
    robot = kr15()
    key = pool._key(robot, {"n_obstacles": 0})
    planted_folder = shared / "scenario-pools" / key
    planted_folder.mkdir(parents=True)
    for folder in (shared, shared / "scenario-pools", planted_folder):
        folder.chmod(0o777)
    payload = GOOD.replace('"case"', '"random-1"')
    (planted_folder / "seed-1.toml").write_text(f"# sha256 {hashlib.sha256(payload.encode()).hexdigest()}\n{payload}")
    with pytest.warns(RuntimeWarning, match=r"is writable by group or others \(mode 0o777\); the pool is not cached"):
        got = scenarios.random_pool(1, seed=1, robot=robot, n_obstacles=0, progress=False)
    assert got[0] != scenarios.loads(payload) and got[0] == random_scenario(1, robot, n_obstacles=0)
    assert [p.name for p in planted_folder.iterdir()] == ["seed-1.toml"]


def test_the_pool_cache_folder_is_never_relative(monkeypatch):
    from pathlib import Path

    from nurbs_env.scenarios import pool

    monkeypatch.delenv("NURBS_ENV_CACHE_DIR", raising=False)
    for value in ("", "relative/cache"):
        monkeypatch.setenv("XDG_CACHE_HOME", value)
        assert pool.cache_dir() == Path.home().absolute() / ".cache" / "nurbs-env"
    monkeypatch.setenv("NURBS_ENV_CACHE_DIR", "rel")
    assert pool.cache_dir().is_absolute()


def test_a_pool_cached_by_another_objective_version_is_not_read(monkeypatch):
    from nurbs_env import objective_version
    from nurbs_env.robots import kr15
    from nurbs_env.scenarios import pool

    robot = kr15()
    now = pool._key(robot, {"n_obstacles": 0})
    monkeypatch.setattr(objective_version, "OBJECTIVE_VERSION", objective_version.OBJECTIVE_VERSION + 1)
    assert pool._key(robot, {"n_obstacles": 0}) != now


# ---------------------------------------------------------------- bounds on the work a scenario asks for

def _via_rows(k: int) -> list[list[float]]:
    """k distinct joint vectors [rad]."""
    return [[0.01 * i, 0.1, 0.2, 0.0, 0.5, 0.0] for i in range(k)]


def _refused(make, field: str, *parts: str) -> None:
    with pytest.raises(ScenarioError) as info:
        make()
    assert info.value.field == field and str(info.value).startswith(field), str(info.value)
    for part in parts:
        assert part in str(info.value), str(info.value)
    assert "\n" not in str(info.value)


def test_ik_iterations_and_tolerances_are_bounded():
    from nurbs_env.scenarios.scenario import IK_POS_TOL_RANGE, IK_ROT_TOL_RANGE, MAX_IK_ITERATIONS

    assert IKSettings(max_iterations=MAX_IK_ITERATIONS).max_iterations == 1_000
    _refused(lambda: IKSettings(max_iterations=MAX_IK_ITERATIONS + 1), "ik.max_iterations", "in [1, 1,000]",
             "0.8 us per sample", "got 1001")
    for key, (low, high), unit in (("pos_tol", IK_POS_TOL_RANGE, "[m]"), ("rot_tol", IK_ROT_TOL_RANGE, "[rad]")):
        assert getattr(IKSettings(**{key: low}), key) == low and getattr(IKSettings(**{key: high}), key) == high
        below, above = np.nextafter(low, 0.0), np.nextafter(high, 1.0)
        _refused(lambda: IKSettings(**{key: below}), f"ik.{key}", f">= {low:g} {unit}", "rounding",
                 f"got {float(below)!r}")
        _refused(lambda: IKSettings(**{key: above}), f"ik.{key}", f"<= {high:g} {unit}", f"got {float(above)!r}")


def test_via_point_and_obstacle_counts_are_bounded():
    from nurbs_env.scenarios.scenario import MAX_OBSTACLES, MAX_VIA_POINTS

    assert Scenario(name="k", via_joints=_via_rows(MAX_VIA_POINTS)).n_via == MAX_VIA_POINTS == 100
    _refused(lambda: Scenario(name="k", via_joints=_via_rows(MAX_VIA_POINTS + 1)), "via_joints",
             "at most 100 rows", "quadratically", "got 101 rows")
    poses = [[0.5 + 0.01 * i, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0] for i in range(MAX_VIA_POINTS + 1)]
    assert Scenario(name="k", via_poses=poses[:-1]).n_via == MAX_VIA_POINTS
    _refused(lambda: Scenario(name="k", via_poses=poses), "via_poses", "at most 100 rows", "got 101 rows")
    rows = [(3.0, 3.0, 0.05, 0.0, 1.0)] * (MAX_OBSTACLES + 1)
    assert len(Scenario(name="m", via_joints=_via_rows(2), obstacles=rows[:-1]).obstacles) == MAX_OBSTACLES == 1_000
    _refused(lambda: Scenario(name="m", via_joints=_via_rows(2), obstacles=rows), "obstacles",
             "at most 1,000 rows", "18 us and 19 kB per obstacle", "got 1001 rows")


def test_builtin_scenarios_lie_inside_the_bounds():
    from nurbs_env.scenarios.scenario import (IK_POS_TOL_RANGE, IK_ROT_TOL_RANGE, MAX_IK_ITERATIONS, MAX_OBSTACLES,
                                              MAX_VIA_POINTS)

    for name in scenarios.names():
        s = scenarios.load(name)
        assert s.n_via <= MAX_VIA_POINTS and len(s.obstacles) <= MAX_OBSTACLES
        assert s.ik.max_iterations <= MAX_IK_ITERATIONS
        assert IK_POS_TOL_RANGE[0] <= s.ik.pos_tol <= IK_POS_TOL_RANGE[1]
        assert IK_ROT_TOL_RANGE[0] <= s.ik.rot_tol <= IK_ROT_TOL_RANGE[1]


def test_random_scenario_counts_are_bounded_before_any_draw():
    from nurbs_env.robots import kr15

    robot = kr15()
    with pytest.raises(ValueError, match=r"^n_via must be an int in \[2, 100\] \(.*\); got 101$"):
        random_scenario(0, robot, n_via=101)
    with pytest.raises(ValueError, match=r"^n_obstacles must lie in \[0, 1,000\] \(.*\); got \(0, 1001\)$"):
        random_scenario(0, robot, n_obstacles=(0, 1001))
