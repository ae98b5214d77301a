"""Scene files wherever a scenario name is accepted: icf_jax scenario files and MotionBenchMaker
planning scenes (with their requests), read as the library's own loaders read them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import DATA, run_icf

from icf_jax.robot.source import mbm_panda
from icf_jax.world.mbm import load_mbm_problem
from icf_jax.world.obstacles import Motion, Obstacle
from icf_jax.world.scenarios import end_effector_pose
from icf_jax.world.scene_files import SceneFileError, resolve_scenario

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "pillars.yaml"
BOX = DATA / "mbm" / "problems" / "box_panda"


def test_example_scenario_file():
    sc = resolve_scenario(str(EXAMPLE))
    assert sc.name == "pillars" and sc.time_limit == 30.0 and sc.source == str(EXAMPLE)
    np.testing.assert_array_equal(sc.q_start, [0.656, 0.051, 0.005, -1.947, 0.0, 1.998, 1.447])
    pos, rot = end_effector_pose(sc.robot, sc.q_goal)  # the goal pose: C MuJoCo's FK of q_goal
    np.testing.assert_allclose(sc.goal_pos, pos, atol=1e-12)
    np.testing.assert_allclose(sc.goal_rot, rot, atol=1e-12)
    assert sc.obstacles[0] == Obstacle(
        "cylinder", (0.04, 0.3), (0.5, 0.12, 0.3), name="pillar_left"
    )
    drone = sc.obstacles[3]
    assert drone.motion == Motion("constant", velocity=(0.0, -0.05, 0.0)) and sc.is_dynamic


def test_mbm_scene_file_is_the_benchmark_problem():
    """A scene file alone: its request beside it, the URDF found above it, the problem the same
    as the benchmark's loader makes (position-only success, as robometrics judges)."""
    sc = resolve_scenario(str(BOX / "scene0001.yaml"))
    ref = load_mbm_problem(
        BOX / "scene0001.yaml",
        BOX / "request0001.yaml",
        mbm_panda(DATA / "panda_mbm" / "panda_spherized.urdf"),
    )
    assert sc.obstacles == ref.obstacles and sc.name == ref.name == "box_panda/scene0001"
    np.testing.assert_array_equal(sc.q_start, ref.q_start)
    np.testing.assert_array_equal(sc.goal_pos, ref.goal_pos)
    assert sc.rotation_tolerance == np.inf and sc.source == str((BOX / "scene0001.yaml").resolve())


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("format: icf-scenario/1\nq_start: [0, 0]\n", "q_start: expected 7 finite numbers"),
        ("format: icf-scenario/1\nspeed: 3\n", "unknown keys ['speed']"),
        ("format: icf-scenario/1\nrobot: ur5\n", "robot: expected 'panda'"),
        (
            "format: icf-scenario/1\nq_start: [0,0,0,-2,0,2,0]\nq_goal: [0,0,0,-2,0,2,0]\n"
            "obstacles:\n  - {shape: cone, size: [1], pos: [0, 0, 0]}\n",
            "obstacles[0]: ",
        ),
        (
            "format: icf-scenario/1\nq_start: [0,0,0,-2,0,2,0]\nq_goal: [0,0,0,-2,0,2,0]\n"
            "time_limit: -1\n",
            "time_limit: expected seconds",
        ),
        ("just: text\n", "neither a MoveIt planning scene"),
        ("world: {collision_objects: []}\n", "request file"),
        ("a: [1,\n", "malformed YAML"),
    ],
)
def test_bad_scene_files_name_the_field(tmp_path, text, message):
    path = tmp_path / "my.yaml"
    path.write_text(text)
    with pytest.raises(SceneFileError, match=None) as err:
        resolve_scenario(str(path))
    assert message in str(err.value) and str(path) in str(err.value)


def test_unknown_name_or_suffix():
    with pytest.raises(SceneFileError, match="or a .yaml scene file"):
        resolve_scenario("static9")
    with pytest.raises(SceneFileError, match="scene file not found"):
        resolve_scenario("/no/such/scene.yaml")


@pytest.mark.slow
def test_icf_run_on_a_motionbenchmaker_file(tmp_path):
    """`icf run` on a MotionBenchMaker problem file, end to end: ICF-RRTConnect reaches the
    grasp pose (within 1 cm, no collision) and the result names the file it came from."""
    out = tmp_path / "run"
    scene = BOX / "scene0001.yaml"
    result = run_icf("run", str(scene), "--method", "icf-rrtconnect", "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stdout + result.stderr
    data = json.loads((out / "result.json").read_text())
    assert data["success"] is True and data["scenario"] == "box_panda/scene0001"
    assert data["scenario_source"] == str(scene.resolve())
    assert data["final_position_error"] < 0.01 and data["min_clearance"] > 0.0
    bad = run_icf("run", str(tmp_path / "nothing.yaml"), "--quiet")
    assert bad.returncode == 2 and "scene file not found" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_bench_table_cells_take_scene_files():
    """`icf bench table --scenarios` takes files: global planners only on static ones."""
    from icf_jax.bench.table import cells

    box = str(BOX / "scene0001.yaml")
    got = cells(["cf", "rrtconnect"], ["dynamic1", str(EXAMPLE), box])
    assert got == [("cf", "dynamic1"), ("cf", str(EXAMPLE)), ("cf", box), ("rrtconnect", box)]
