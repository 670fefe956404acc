"""robosuite, imported quietly and checked: the pinned version, env and robot names, a pose controller.

Every module of this family imports robosuite through `load()`. Quiet: robosuite reads an optional
`robosuite.macros_private` module over its `macros.py` defaults (its documented way to change macros;
without one it logs three warnings at import, then two more about optional packages this project does
not use: robosuite_models and mink's whole-body IK). `load()` provides that module, in memory, before the
first import, setting only the console log level to ERROR, so a real robosuite error still prints.

Checks (each an `InputError` before any work): the installed robosuite is the pinned one
(`ROBOSUITE_VERSION`, the pin in constraints.txt); an env or robot name robosuite does not know; a
controller that cannot take absolute pose targets (this project's actions are target poses).
"""

from __future__ import annotations

import copy
import importlib.metadata
import sys
import types
from typing import Any

from tasks.errors import InputError

ROBOSUITE_VERSION = "1.5.2"  # == the pin in constraints.txt (tests/tasks/test_robosuite_inputs.py)
COMPOSITE = "BASIC"  # robosuite's composite controller: one part controller per body part
ARM_CONTROLLER = "OSC_POSE"  # the only arm controller taking a 6-DoF pose target
CONTROL_HZ = 20

_MACROS = {"CONSOLE_LOGGING_LEVEL": "ERROR"}


def check_version(installed: str) -> None:
    if installed != ROBOSUITE_VERSION:
        raise InputError(f"robosuite {installed} is installed; this project's robosuite tasks need robosuite=="
                         f"{ROBOSUITE_VERSION} (pip install -c constraints.txt robosuite=={ROBOSUITE_VERSION})")


def load() -> types.ModuleType:
    """The robosuite package, imported once with the private macros above, after the version check."""
    if "robosuite" not in sys.modules:
        # The installed distribution's version, read before importing anything of it (another version's
        # import could itself fail or warn).
        try:
            check_version(importlib.metadata.version("robosuite"))
        except importlib.metadata.PackageNotFoundError:
            raise InputError(f"robosuite is not installed; the robosuite tasks need robosuite=="
                             f"{ROBOSUITE_VERSION} (pip install -c constraints.txt .)") from None
        private = types.ModuleType("robosuite.macros_private")
        private.__dict__.update(_MACROS)
        sys.modules.setdefault("robosuite.macros_private", private)
    import robosuite

    check_version(robosuite.__version__)
    return robosuite


def check_env(env_name: str, robot: str, source: str) -> None:
    """`env_name` and `robot` are known to robosuite (`source`: where the names came from)."""
    suite = load()
    if env_name not in suite.ALL_ENVIRONMENTS:
        raise InputError(f"{source}: env_name {env_name!r} is not a robosuite environment; known: "
                         f"{', '.join(sorted(suite.ALL_ENVIRONMENTS))}")
    if robot not in suite.ALL_ROBOTS:
        raise InputError(f"{source}: robot {robot!r} is not a robosuite robot; known: "
                         f"{', '.join(sorted(suite.ALL_ROBOTS))}")


def pose_controller(robot: str, arm: dict[str, Any] | None = None) -> dict[str, Any]:
    """robosuite's own BASIC composite controller config for `robot`, its right arm's OSC_POSE taking
    absolute targets in the world frame (`input_type` "absolute", `input_ref_frame` "world"), with the
    given overrides of that arm's config (e.g. gains)."""
    from robosuite.controllers import load_composite_controller_config

    load()
    config = load_composite_controller_config(controller=COMPOSITE, robot=robot)
    config["body_parts"]["right"].update({"input_type": "absolute", "input_ref_frame": "world", **(arm or {})})
    return config


def check_pose_controller(config: dict[str, Any], source: str) -> None:
    """The controller config takes absolute pose targets: composite BASIC, right arm OSC_POSE with
    input_type "absolute" in the world frame, fixed impedance (else the action carries gains)."""
    want = {"type": ARM_CONTROLLER, "input_type": "absolute", "input_ref_frame": "world",
            "impedance_mode": "fixed"}
    if config.get("type") != COMPOSITE:
        raise InputError(f"{source}: controller type {config.get('type')!r} cannot take this project's pose "
                         f"targets; allowed: {COMPOSITE!r}")
    arm = config.get("body_parts", {}).get("right")
    if arm is None:
        raise InputError(f"{source}: controller has no body_parts.right arm; allowed: an {ARM_CONTROLLER} arm")
    for field, allowed in want.items():
        if arm.get(field, "fixed" if field == "impedance_mode" else None) != allowed:
            raise InputError(f"{source}: controller body_parts.right.{field} is {arm.get(field)!r}, which cannot "
                             f"take absolute pose targets; allowed: {allowed!r}")


def env_kwargs(robot: str, controller: dict[str, Any], **overrides: Any) -> dict[str, Any]:
    """The keyword arguments of `robosuite.make` this project uses (JSON-able: robomimic's `env_kwargs`)."""
    kwargs = {"robots": [robot], "controller_configs": copy.deepcopy(controller), "control_freq": CONTROL_HZ,
              "has_renderer": False, "has_offscreen_renderer": False, "use_camera_obs": False,
              "use_object_obs": True, "reward_shaping": False, "ignore_done": True, "hard_reset": False,
              "lite_physics": True}
    kwargs.update(overrides)
    return kwargs
