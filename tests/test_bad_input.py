"""Bad input, through the `icf` command and the Python API: each case is refused before any work
starts, with exit code 2 (CLI) or a ValueError (API) and one line that names the bad value.

The CLI cases call ``icf_jax.cli.main`` in this process (the same code path as the installed
``icf`` command, without an interpreter start per case); argparse's own errors exit with 2 too.
"""

from __future__ import annotations

import shutil

import jax.numpy as jnp
import numpy as np
import pytest
import yaml
from conftest import DATA

import icf_jax as ij
from icf_jax.cli import main
from icf_jax.control import DEFAULTS, PARAM_RANGES, check_param, make_params
from icf_jax.planners.reactive import Controller
from icf_jax.robot.source import panda_source
from icf_jax.world.camera import Camera
from icf_jax.world.cloud import cloud_at
from icf_jax.world.obstacles import ObstacleError
from icf_jax.world.scenarios import end_effector_pose
from icf_jax.world.scene import build_world

MBM_FAMILY = DATA / "mbm" / "problems" / "bookshelf_small_panda"


def _icf(capsys, *argv: str) -> tuple[int, str]:
    """Exit code and the last stderr line of ``icf ARGV``."""
    try:
        code = main(list(argv))
    except SystemExit as e:  # argparse
        code = int(e.code or 0)
    err = capsys.readouterr().err.strip().splitlines()
    return code, err[-1] if err else ""


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Damaged run folders, a scene file with a start outside the limits and one whose start
    collides, and an MBM problem whose start is outside the limits."""
    root = tmp_path_factory.mktemp("bad")
    (root / "empty_json").mkdir()
    (root / "empty_json" / "result.json").write_text("{}\n")
    np.savez(root / "empty_json" / "trajectory.npz", t=np.zeros(2), q=np.zeros((2, 7)),
             ee_pos=np.zeros((2, 3)))  # fmt: skip
    (root / "cut_npz").mkdir()
    (root / "cut_npz" / "result.json").write_text(
        '{"scenario": "static1-compact", "method": "cf", "reason": "success"}\n'
    )
    np.savez(root / "cut_npz" / "full.npz", t=np.zeros(50), q=np.zeros((50, 7)),
             ee_pos=np.zeros((50, 3)))  # fmt: skip
    blob = (root / "cut_npz" / "full.npz").read_bytes()
    (root / "cut_npz" / "trajectory.npz").write_bytes(blob[: len(blob) // 2])
    (root / "a_file").write_text("not a folder\n")
    doc = yaml.safe_load((DATA.parents[1] / "examples" / "pillars.yaml").read_text())
    outside = dict(doc, q_start=[3.5, 0.051, 0.005, -1.947, 0.0, 1.998, 1.447])
    (root / "outside.yaml").write_text(yaml.safe_dump(outside))
    # the start's hand inside a box around the start's end-effector position
    pos, _ = end_effector_pose(panda_source(), np.asarray(doc["q_start"]))
    box = {"name": "on_the_hand", "shape": "box", "size": [0.05, 0.05, 0.05],
           "pos": [float(v) for v in pos]}  # fmt: skip
    colliding = dict(doc, obstacles=[*doc["obstacles"], box])
    (root / "colliding.yaml").write_text(yaml.safe_dump(colliding))
    fam = root / "mbm" / "problems" / "bookshelf_small_panda"
    fam.mkdir(parents=True)
    shutil.copy(MBM_FAMILY / "scene0001.yaml", fam / "scene0001.yaml")
    req = yaml.safe_load((MBM_FAMILY / "request0001.yaml").read_text())
    req["start_state"]["joint_state"]["position"][3] = -3.5  # joint 4's range: [-3.07, -0.07]
    (fam / "request0001.yaml").write_text(yaml.safe_dump(req))
    shutil.copytree(DATA / "panda_mbm", root / "mbm" / "panda_mbm")
    return root


CLI_CASES = [
    # (argv, text the one-line message must contain)
    (["run", "static1-compact", "--set", "dt=1e30"], "parameter dt = '1e30' is outside (0, 0.1]"),
    (["run", "static1-compact", "--set", "k_cf=-1"], "parameter k_cf = '-1' is outside [0, 100]"),
    (["run", "static1-compact", "--set", "v_min=0.5"], "v_min = 0.5 exceeds v_max = 0.3"),
    (["run", "static1-compact", "--set", "d_range=inf"], "parameter d_range = 'inf' is outside"),
    (["run", "static1-compact", "--set", "nosuch=1"], "unknown parameter 'nosuch'"),
    (["run", "static1-compact", "--set", "v_max=abc"], "--set v_max: 'abc' is not a number"),
    (["run", "static1-compact", "--set", "v_max"], "--set expects NAME=VALUE, got 'v_max'"),
    (["run", "static1-compact", "--seed", "-1"], "expected an integer >= 0, got '-1'"),
    (["run", "static1-compact", "--seed", "1.5"], "expected an integer >= 0, got '1.5'"),
    (["run", "static1-compact", "--budget", "-1"], "expected seconds in (0, 3600], got '-1'"),
    (["run", "static1-compact", "--budget", "nan"], "expected seconds in (0, 3600], got 'nan'"),
    (["run", "static1-compact", "--refine", "-2"], "expected an integer in 0..1000, got '-2'"),
    (["run", "static1-compact", "--mode", "fast"], "unknown --mode 'fast'"),
    (
        ["run", "static1-compact", "--goal", "nan", "0", "0"],
        "--goal [nan, 0.0, 0.0] must be finite",
    ),
    (["run", "static1-compact", "--goal", "1", "2"], "--goal: expected 3 arguments"),
    (["run", "static1-compact", "--method", "nope"], "unknown method 'nope'"),
    (["run", "nosuch"], "unknown scenario 'nosuch'"),
    (
        ["run", "static1-compact", "--out", "/proc/icf-nope"],
        "--out '/proc/icf-nope': cannot write there",
    ),
    (["run", "static1-compact", "--out", "{root}/a_file"], "a_file': cannot write there"),
    (
        ["run", "static1-compact", "--sensor", "camera", "--cameras", "nope"],
        "unknown cameras ['nope']",
    ),
    (["run", "static1-compact", "--sensor", "lidar"], "invalid choice: 'lidar'"),
    (["run", "static1-compact", "--robot", "ur10"], "unknown robot 'ur10'; expected one of"),
    (["bench", "table", "--robot", "kuka"], "unknown robot 'kuka'; expected one of"),
    (["bench", "random", "--n", "1", "--robot", "kuka"], "unknown robot 'kuka'; expected one of"),
    (["bench", "ablation", "--robot", "kuka"], "unknown robot 'kuka'; expected one of"),
    (
        ["run", "static1-compact", "--method", "rrtconnect", "--set", "v_max=0.2"],
        "--set does not apply",
    ),
    (["run", "{root}/outside.yaml"], "outside.yaml: start configuration puts joint1 at 3.5000"),
    (["run", "{root}/colliding.yaml"], "colliding.yaml: start configuration collides:"),
    (
        ["run", "{root}/mbm/problems/bookshelf_small_panda/scene0001.yaml"],
        "start configuration puts panda_joint4 at -3.5000 rad, outside its range",
    ),  # fmt: skip
    (["run", "{root}/missing.yaml"], "missing.yaml: scene file not found"),
    (["bench", "random", "--time-limit", "-1"], "expected seconds in (0, 3600], got '-1'"),
    (["bench", "random", "--time-limit", "inf"], "expected seconds in (0, 3600], got 'inf'"),
    (["bench", "random", "--n", "0"], "expected an integer >= 1, got '0'"),
    (["bench", "random", "--jobs", "0"], "expected an integer in 1..100000, got '0'"),
    (["bench", "random", "--address", "auto"], "--address needs --backend ray"),
    (["bench", "random", "--methods", "nope", "--out", "{root}/b1"], "unknown methods ['nope']"),
    (["bench", "random", "--out", "/proc/icf-nope"], "--out '/proc/icf-nope': cannot write"),
    (["bench", "table", "--successes", "0"], "expected an integer >= 1, got '0'"),
    (["bench", "mbm", "{root}/nothing", "--out", "{root}/b2"], "not a folder of MotionBench"),
    (["bench", "mbm", "{root}/mbm/problems", "--first", "0"], "expected an integer >= 1, got '0'"),
    (["bench", "mbm", "{root}/mbm/problems", "--sample", "-3"], "expected an integer >= 1"),
    (["viz", "static1-compact", "--port", "99999"], "expected an integer in 1..65535, got '99999'"),
    (["viz", "static1-compact", "--record", "/proc/icf-nope/x.viser"], "--record '/proc/icf-nope'"),
    (["replay", "{root}/empty_json"], "result.json: not an `icf run` result (missing"),
    (["replay", "{root}/cut_npz"], "trajectory.npz: damaged or not a trajectory"),
    (["replay", "{root}/nothing"], "result.json not found: not an `icf run --out` folder"),
    (["demo", "--batch", "0"], "expected an integer in 1..1048576, got '0'"),
]


@pytest.mark.parametrize(("argv", "message"), CLI_CASES, ids=[" ".join(a) for a, _ in CLI_CASES])
def test_cli_refuses_bad_input_with_one_line(capsys, files, argv, message):
    code, line = _icf(capsys, *(a.replace("{root}", str(files)) for a in argv))
    assert code == 2, line
    assert message.replace("{root}", str(files)) in line, line


def test_mbm_suite_leaves_out_invalid_problems(capsys, files, tmp_path):
    """A problem whose start is outside the joint limits is bad input, not a collision of the
    method: the suite says so and runs nothing for it (previously scored as a failure)."""
    code = main(["bench", "mbm", str(files / "mbm" / "problems"), "--methods", "rrtconnect",
                 "--out", str(tmp_path)])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0
    assert "left out (invalid problem)" in out and "panda_joint4 at -3.5000" in out
    assert not (tmp_path / "runs.jsonl").exists() or not (tmp_path / "runs.jsonl").read_text()


# -- the Python API -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ctrl():
    sc = ij.load_scenario("static1-compact")
    world = build_world(sc)
    cloud = cloud_at(world.template, world.obstacles, 0.0)
    c = Controller(world.model, make_params(world.model, 1, "cf"), sc.goal_pos, sc.goal_rot)
    return c, cloud, np.asarray(sc.q_start)


def _first_valid(cloud) -> int:
    return int(np.flatnonzero(np.asarray(cloud.valid))[0])


API_CASES = [
    ("q text", lambda c, cl, q: c.command("abc", np.zeros(7), cl),
     "joint positions q [rad]: expected 7 numbers, got 'abc'"),
    ("q length", lambda c, cl, q: c.command(q[:6], np.zeros(7), cl),
     "joint positions q [rad]: expected shape (7,), got (6,)"),
    ("q NaN", lambda c, cl, q: c.command(q * np.nan, np.zeros(7), cl),
     "joint positions q [rad] contains NaN/inf"),
    # found through the command (an inf dq alone would be clipped to a finite command)
    ("dq inf", lambda c, cl, q: c.command(q, np.full(7, np.inf), cl),
     "joint velocities dq [rad/s] contains NaN/inf"),
    ("dq NaN in a list", lambda c, cl, q: c.command(q, [0.0] * 6 + [np.nan], cl),
     "joint velocities dq [rad/s] contains NaN/inf"),
    ("q float64 overflow", lambda c, cl, q: c.command(q + 1e300, np.zeros(7), cl),
     "joint positions q [rad] contains NaN/inf"),
    ("valid length", lambda c, cl, q: c.command(q, np.zeros(7), cl.replace(valid=cl.valid[:-1])),
     "cloud valid and obstacle_id must have shape (256,), got (255,)"),
    ("valid dtype", lambda c, cl, q: c.command(
        q, np.zeros(7), cl.replace(valid=cl.valid.astype(jnp.float32))),
     "cloud valid: expected a bool mask, got dtype float32"),
    ("ids dtype", lambda c, cl, q: c.command(
        q, np.zeros(7), cl.replace(obstacle_id=cl.obstacle_id.astype(jnp.float32))),
     "cloud obstacle_id: expected integers, got dtype float32"),
    ("points int", lambda c, cl, q: c.command(
        q, np.zeros(7), cl.replace(points=cl.points.astype(jnp.int32))),
     "cloud points: expected floats, got dtype int32"),
    ("NaN at a valid point", lambda c, cl, q: c.command(
        q, np.zeros(7), cl.replace(normals=cl.normals.at[3].set(jnp.nan))),
     "cloud normals contain NaN/inf at valid points [3]"),
    ("ids beyond the field vectors", lambda c, cl, q: c.command(
        q, np.zeros(7), cl.replace(obstacle_id=cl.obstacle_id.at[_first_valid(cl)].set(5))),
     "cloud obstacle_id: expected ids 0..0 (the parameters' field vectors) at valid points, "
     "got [5]"),
    ("not a cloud", lambda c, cl, q: c.command(q, np.zeros(7), np.zeros((5, 3))),
     "cloud: expected a PointCloud, got ndarray"),
    ("goal NaN", lambda c, cl, q: Controller(c.model, c.params, [np.nan, 0, 0], c.goal_rot),
     "goal position [m] contains NaN/inf"),
    ("goal not a rotation", lambda c, cl, q: Controller(c.model, c.params, c.goal_pos,
                                                        np.eye(3) * 2),
     "goal rotation is not a rotation matrix"),
    ("make_params dt", lambda c, cl, q: make_params(c.model, 1, "cf", dt=1e30),
     "parameter dt = 1e+30 is outside (0, 0.1]"),
    ("make_params tau 0", lambda c, cl, q: make_params(c.model, 1, "cf", tau=0.0),
     "parameter tau = 0.0 is outside (0, 10]"),
    ("make_params law", lambda c, cl, q: make_params(c.model, 1, "pid"),
     "unknown control law 'pid'"),
    ("camera width", lambda c, cl, q: Camera("c", (1, 0, 1), (0, 0, 0), width=0),
     "width = 0; expected 1..4096 pixels"),
    ("camera at its target", lambda c, cl, q: Camera("c", (1, 0, 1), (1, 0, 1)),
     "target equals pos"),
]  # fmt: skip


@pytest.mark.parametrize(("call", "message"), [c[1:] for c in API_CASES],
                         ids=[c[0] for c in API_CASES])  # fmt: skip
def test_api_refuses_bad_input_with_one_line(ctrl, call, message):
    c, cloud, q = ctrl
    with pytest.raises((ValueError, ObstacleError)) as err:
        call(c, cloud, q)
    assert message in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_clouds_the_controller_accepts(ctrl):
    """An empty cloud (nothing sensed) and NaN at masked-out points (a depth image's holes) are
    valid input: the command equals the one for no obstacles / for the same cloud without NaN
    (previously a NumPy reduction error and a FloatingPointError)."""
    c, cloud, q = ctrl
    dq = np.zeros(7)
    none_valid = cloud.replace(valid=jnp.zeros_like(cloud.valid))
    empty = cloud.replace(points=cloud.points[:0], normals=cloud.normals[:0],
                          velocities=cloud.velocities[:0], valid=cloud.valid[:0],
                          obstacle_id=cloud.obstacle_id[:0])  # fmt: skip
    np.testing.assert_allclose(c.command(q, dq, empty), c.command(q, dq, none_valid), atol=1e-6)
    masked = cloud.valid.at[:5].set(False)
    clean = cloud.replace(valid=masked)
    holes = clean.replace(points=clean.points.at[:5].set(jnp.nan),
                          normals=clean.normals.at[:5].set(jnp.inf))  # fmt: skip
    np.testing.assert_allclose(c.command(q, dq, holes), c.command(q, dq, clean), atol=1e-7)


def test_one_table_of_parameter_ranges():
    """Every parameter has a range, every default is inside it, and the bounds are exact."""
    assert set(PARAM_RANGES) == set(DEFAULTS)
    for name, value in DEFAULTS.items():
        assert check_param(name, value) == value
        lo, hi, closed = PARAM_RANGES[name]
        assert check_param(name, hi) == hi
        with pytest.raises(ValueError, match=f"parameter {name} = "):
            check_param(name, hi * 1.0001 + 1e-9)
        if closed:
            assert check_param(name, lo) == lo
        else:
            with pytest.raises(ValueError, match="is outside"):
                check_param(name, lo)
