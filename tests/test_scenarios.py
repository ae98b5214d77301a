"""The five named scenarios, the random generator and the MotionBenchMaker loader."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import MBM, PANDA_URDF, SHARED_MBM, assert_close, needs_shared

from icf_jax.robot.source import mbm_panda
from icf_jax.world.generator import CLEARANCE, random_scenario
from icf_jax.world.mbm import (
    MBMError,
    load_mbm_problem,
    load_request,
    load_scene,
    mbm_problem_files,
)
from icf_jax.world.mujoco_scene import Judge
from icf_jax.world.scenarios import SCENARIOS, end_effector_pose, load_scenario


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_named_scenario_start_and_goal_are_collision_free(name):
    sc = load_scenario(name)
    assert sc.name == name
    judge = Judge(sc.robot, sc.obstacles)
    assert judge.clearance(sc.q_start, 0.0).distance > 0.0
    assert judge.clearance(sc.q_goal, 0.0).distance > 0.0
    pos, rot = end_effector_pose(sc.robot, sc.q_goal)
    assert_close(pos, sc.goal_pos, 0)
    assert_close(rot @ rot.T, np.eye(3), 1e-9)
    assert sc.is_dynamic == name.startswith(("dynamic", "complex"))


def _straight_line(sc, n=101):
    start, _ = end_effector_pose(sc.robot, sc.q_start)
    return start, [start + s * (sc.goal_pos - start) for s in np.linspace(0, 1, n)]


@pytest.mark.parametrize("name", ["static1", "static1-compact"])
def test_static1_straight_line_is_blocked(name):
    sc = load_scenario(name)
    _, line = _straight_line(sc)
    ball = sc.obstacles[0]
    assert min(np.linalg.norm(p - np.asarray(ball.pos)) for p in line) < ball.size[0]


@pytest.mark.parametrize("name", ["static2", "static2-compact"])
def test_static2_window_blocks_the_joint_interpolation(name):
    """The window scene is hard: moving the goal configuration's joints linearly from the
    start collides (the elbow must move out of the way)."""
    sc = load_scenario(name)
    judge = Judge(sc.robot, sc.obstacles)
    path = [sc.q_start + s * (sc.q_goal - sc.q_start) for s in np.linspace(0, 1, 41)]
    assert min(judge.clearance(q).distance for q in path) < 0


def test_paper_scale_scenes_have_the_papers_scale():
    """The redesigned scenes' straight end-effector lines are 0.95-1.2 m (the paper's paths
    1.3-2.2 m are detours around what blocks them); the compact ones' are shorter."""
    for name in ("static1", "static2", "dynamic1", "dynamic2", "complex"):
        start, _ = _straight_line(load_scenario(name), 2)
        assert 0.95 < np.linalg.norm(load_scenario(name).goal_pos - start) < 1.25, name
    start, _ = _straight_line(load_scenario("static2-compact"), 2)
    assert np.linalg.norm(load_scenario("static2-compact").goal_pos - start) < 0.4


def test_dynamic1_ball_crosses_the_path_when_the_robot_gets_there():
    """The ball's centre is at the end effector's height 2 s in, at the middle of the path."""
    sc = load_scenario("dynamic1")
    start, _ = _straight_line(sc, 2)
    ball = sc.obstacles[0]
    at = np.asarray(ball.position_at(2.0))
    assert abs(at[2] - start[2]) < 2e-3 and abs(at[1] - (start[1] + sc.goal_pos[1]) / 2) < 2e-3


def test_dynamic2_box_parks_before_the_goal_then_rises():
    sc = load_scenario("dynamic2")
    box = sc.obstacles[1]
    parked = [np.asarray(box.position_at(t)) for t in (3.0, 7.0, 12.0)]
    assert all(np.allclose(p, parked[0]) for p in parked)
    # between the path's middle and the goal, on the goal's side of the line
    assert sc.goal_pos[1] < parked[0][1] < 0 and np.asarray(box.position_at(18.0))[2] == 0.9
    judge = Judge(sc.robot, sc.obstacles)
    # the reference goal configuration is clear while the box is parked and after it rose
    assert min(judge.clearance(sc.q_goal, t).distance for t in (0.0, 3.0, 12.0, 18.0)) > 0.03


def test_complex_needs_a_way_over_the_wall_between_wall_and_slab():
    """The paper-scale complex scene: the straight end-effector line and the joint interpolation
    both go through the wall; over the wall the gap to the slab is 0.36 m."""
    sc = load_scenario("complex")
    judge = Judge(sc.robot, sc.obstacles)
    path = [sc.q_start + s * (sc.q_goal - sc.q_start) for s in np.linspace(0, 1, 41)]
    assert min(judge.clearance(q).distance for q in path) < 0
    wall, slab = sc.obstacles[:2]
    start, _ = end_effector_pose(sc.robot, sc.q_start)
    assert np.sign(start[1]) != np.sign(sc.goal_pos[1]) and abs(start[1]) > wall.size[1]
    assert start[2] < wall.pos[2] + wall.size[2] and sc.goal_pos[2] < wall.pos[2] + wall.size[2]
    gap = (slab.pos[2] - slab.size[2]) - (wall.pos[2] + wall.size[2])
    assert abs(gap - 0.36) < 1e-9


def test_unknown_scenario_is_named():
    with pytest.raises(ValueError, match="unknown scenario 'static9'.*static1"):
        load_scenario("static9")


@pytest.mark.slow
def test_random_scenarios_are_seeded_and_feasible():
    a = random_scenario(11, time_limit=5.0)
    b = random_scenario(11, time_limit=5.0)
    c = random_scenario(12, time_limit=5.0)
    assert a.obstacles == b.obstacles and np.array_equal(a.q_start, b.q_start)
    assert a.obstacles != c.obstacles
    for sc in (a, c):
        judge = Judge(sc.robot, sc.obstacles)
        assert judge.clearance(sc.q_start, 0.0).distance > CLEARANCE
        for t in np.arange(0.0, sc.time_limit + 1e-9, 0.5):
            assert judge.clearance(sc.q_goal, t).distance > CLEARANCE
        assert 1 <= len(sc.obstacles) <= 4
        assert np.linalg.norm(sc.goal_pos - end_effector_pose(sc.robot, sc.q_start)[0]) > 0.25


@pytest.mark.slow
@needs_shared
def test_all_mbm_problems_load_with_collision_free_starts():
    """299 of the 300 shared problems load (start and goal within the joint ranges and free);
    table_pick 0041's goal puts link 7 3.6 mm into an object with this spherized robot: refused
    as bad input, not run as a certain failure."""
    robot = mbm_panda(PANDA_URDF)
    count = 0
    for family in ("box_panda", "table_pick_panda", "bookshelf_small_panda"):
        for scene, request in mbm_problem_files(SHARED_MBM / family):
            if scene.name == "scene0041.yaml" and family == "table_pick_panda":
                why = "request0041.yaml: goal configuration collides: panda_link7/geom10"
                with pytest.raises(MBMError, match=why):
                    load_mbm_problem(scene, request, robot)
                continue
            problem = load_mbm_problem(scene, request, robot)
            clearance = Judge(robot, problem.obstacles).clearance(problem.q_start)
            assert not clearance.colliding, (problem.name, clearance)
            count += 1
    assert count == 299


def test_mbm_round_trip_of_a_hand_checked_example():
    """box_panda/scene0001.yaml, object 'side_cap' and 'Can1', checked by hand against the file."""
    obstacles = {ob.name: ob for ob in load_scene(MBM / "box_panda" / "scene0001.yaml")}
    can = obstacles["Can1"]  # cylinder dimensions [0.14, 0.03] = [height, radius]
    assert can.shape == "cylinder" and can.size == (0.03, 0.07)
    assert_close(can.pos, [0.5408380884576693, 0.3580155146897772, -0.3762264457751537], 0)
    assert_close(can.quat, [0.9972531602635496, 0, 0, 0.07406844364750122], 1e-12)
    cap = obstacles["side_cap"]  # box dimensions [0.7, 0.7, 0.04] are full edge lengths
    assert cap.shape == "box" and cap.size == (0.35, 0.35, 0.02)
    x, y, z, w = [-0.0283616206065852, 0.3818591884381666, 0.06842333535374601, 0.9212477548743235]
    n = np.linalg.norm([x, y, z, w])
    assert_close(cap.quat, np.array([w, x, y, z]) / n, 1e-12)
    q_start, q_goal = load_request(MBM / "box_panda" / "request0001.yaml")
    assert_close(q_start, [0, -0.785, 0, -2.356, 0, 1.571, 0.785], 0)
    assert_close(q_goal[:2], [0.4534448383669427, 1.7628], 0)


def _scene(primitive: str, position: str = "[0, 0, 0]") -> str:
    return (
        "world:\n  collision_objects:\n    - id: a\n"
        f"      primitives: [{primitive}]\n"
        f"      primitive_poses: [{{position: {position}, orientation: [0, 0, 0, 1]}}]\n"
    )


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("world: [unclosed", "malformed YAML"),
        (
            _scene("{type: cone, dimensions: [1]}"),
            r"collision_objects\[0\]\.primitives\[0\]\.type: unknown primitive type 'cone'",
        ),
        (
            _scene("{type: box, dimensions: [1, -1, 1]}"),
            r"primitives\[0\]\.dimensions must be positive",
        ),
        (
            _scene("{type: sphere, dimensions: [1]}", "[0, .nan, 0]"),
            r"primitive_poses\[0\]\.position contains NaN",
        ),
        ("world: {}", "missing field world.collision_objects"),
    ],
)
def test_malformed_scene_files_are_named(tmp_path, text, message):
    path = tmp_path / "scene0042.yaml"
    path.write_text(text)
    with pytest.raises(MBMError, match=message) as err:
        load_scene(path)
    assert "scene0042.yaml" in str(err.value)


def test_request_missing_joint_is_named(tmp_path):
    path = tmp_path / "request0001.yaml"
    path.write_text(
        "start_state:\n  joint_state:\n    name: [panda_joint1]\n    position: [0]\n"
        "goal_constraints:\n  - joint_constraints: [{joint_name: panda_joint1, position: 0}]\n"
    )
    with pytest.raises(MBMError, match=r"request0001\.yaml: start_state\.joint_state lacks"):
        load_request(path)
