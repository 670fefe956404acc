"""Bad input to the robosuite family is refused before any work, naming the field and what is allowed;
robosuite imports quietly."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tasks.errors import InputError
from tasks.robosuite import suite
from tasks.robosuite.lift import Lift

ROOT = Path(__file__).resolve().parents[2]


def test_pinned_version_is_the_constraint():
    pins = dict(re.findall(r"^([A-Za-z0-9_.-]+)==(\S+)$", (ROOT / "constraints.txt").read_text(), re.M))
    assert pins["robosuite"] == suite.ROBOSUITE_VERSION
    suite.check_version(suite.ROBOSUITE_VERSION)


def test_another_robosuite_version_is_refused():
    with pytest.raises(InputError, match=r"robosuite 1\.4\.1 is installed.*robosuite==1\.5\.2"):
        suite.check_version("1.4.1")


def test_unknown_env_and_robot_names():
    with pytest.raises(InputError, match=r"task X: env_name 'Lfit' is not a robosuite environment; known: .*Lift"):
        suite.check_env("Lfit", "Panda", "task X")
    with pytest.raises(InputError, match=r"task X: robot 'Pnada' is not a robosuite robot; known: .*Panda"):
        suite.check_env("Lift", "Pnada", "task X")


def test_a_task_with_a_bad_name_fails_before_building_anything():
    class Typo(Lift):
        name = "Typo"
        env_name = "Lfit"

    with pytest.raises(InputError, match="task Typo: env_name 'Lfit'"):
        Typo().env_kwargs()


@pytest.mark.parametrize(("change", "message"), [
    ({"type": "OSC_POSITION"}, r"body_parts.right.type is 'OSC_POSITION'.*allowed: 'OSC_POSE'"),
    ({"type": "JOINT_VELOCITY"}, r"body_parts.right.type is 'JOINT_VELOCITY'"),
    ({"input_type": "delta"}, r"body_parts.right.input_type is 'delta'.*allowed: 'absolute'"),
    ({"input_ref_frame": "base"}, r"input_ref_frame is 'base'.*allowed: 'world'"),
    ({"impedance_mode": "variable"}, r"impedance_mode is 'variable'.*allowed: 'fixed'"),
])
def test_controllers_that_cannot_take_pose_targets(change, message):
    config = suite.pose_controller("Panda")
    suite.check_pose_controller(config, "here")
    config["body_parts"]["right"].update(change)
    with pytest.raises(InputError, match=message):
        suite.check_pose_controller(config, "here")


def test_robosuites_default_delta_controller_is_refused():
    from robosuite.controllers import load_composite_controller_config

    with pytest.raises(InputError, match="input_type is 'delta'"):
        suite.check_pose_controller(load_composite_controller_config(robot="Panda"), "robosuite default")
    with pytest.raises(InputError, match="controller type 'WHOLE_BODY_IK' cannot take"):
        suite.check_pose_controller({"type": "WHOLE_BODY_IK", "body_parts": {}}, "here")


def test_robosuite_imports_quietly():
    """No macro-file or optional-package warnings on import (robosuite's logger goes to stderr)."""
    env = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    out = subprocess.run([sys.executable, "-c", "from tasks.robosuite import suite; suite.load()"], cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stderr == "" and out.stdout == ""
