"""The `icf` command as a user runs it."""

from __future__ import annotations

import pytest
from conftest import run_icf


@pytest.mark.slow
def test_demo_prints_home_pose_and_timing():
    result = run_icf("demo", "--batch", "8")
    assert result.returncode == 0, result.stderr
    assert "end effector position [m]: [0.3069 0.     0.4869]" in result.stdout
    assert "59 collision spheres" in result.stdout
    assert "batch of 8" in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("demo", "--model", "/no/such/arm.xml"), "robot model file not found: '/no/such/arm.xml'"),
        (("demo", "--batch", "0"), "argument --batch: expected an integer in 1..1048576, got '0'"),
    ],
)
@pytest.mark.slow
def test_bad_input_gives_message_and_exit_code(args, message):
    result = run_icf(*args)
    assert result.returncode == 2
    assert message in result.stderr
