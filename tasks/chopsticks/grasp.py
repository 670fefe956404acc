"""What GraspCube and GraspCoin share: a task whose object is one free body resting on the table, to be
grasped between the sticks and lifted, and the scripted grasp expert that does it.

A grasp task file gives its object (MJCF), its resting height, placement box, noise and GraspParams; the
placement, success predicate and expert live here once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import mujoco
import numpy as np

from tasks import quat
from tasks.chopsticks.task import Task, contact_bodies, place_free_body
from tasks.scripted import ScriptedExpert, action, fold_yaw, step_towards

LIFT_HEIGHT = 0.03  # m above the resting height: "held at least 3 cm above the table"


class GraspTask(Task):
    """Success (true state, after every control step): the object's centre is at least LIFT_HEIGHT above
    its resting height and both sticks touch it (held, not flung). Placements: (x, y, heading) uniform
    in [place_low, place_high], jittered by the task's noise."""

    rest_height: ClassVar[float]  # m, height of the object's centre resting on the table
    place_low: ClassVar[np.ndarray]
    place_high: ClassVar[np.ndarray]
    grasp: ClassVar[GraspParams]

    def sample_placement(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.place_low, self.place_high)

    def place(self, model: mujoco.MjModel, data: mujoco.MjData, placement: np.ndarray,
              rng: np.random.Generator) -> None:
        x, y, yaw = placement + np.array([self.noise.placement_pos] * 2 + [self.noise.placement_yaw]) \
            * rng.standard_normal(3)
        place_free_body(model, data, "object", x, y, self.rest_height, yaw)

    def is_success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        body = self.body_id("object")
        lifted = data.xpos[body][2] - self.rest_height >= LIFT_HEIGHT
        return bool(lifted and held(model, data, body, (self.body_id("stick_l"), self.body_id("stick_r"))))

    def make_expert(self) -> GraspExpert:
        return GraspExpert(self.obs_layout, self.act_layout, self.grasp)


def held(model: mujoco.MjModel, data: mujoco.MjData, body: str | int,
         stick_ids: tuple[int, int] | None = None) -> bool:
    """Both sticks touch the body (a name or an id). Pass the sticks' body ids when calling every step:
    MuJoCo's named lookups cost about as much as the check."""
    body_id = model.body(body).id if isinstance(body, str) else body
    if stick_ids is None:
        stick_ids = (model.body("stick_l").id, model.body("stick_r").id)
    return set(stick_ids) <= contact_bodies(model, data, body_id)


# ---- the scripted expert (each task passes its own GraspParams) -----------------------------------
@dataclass(frozen=True)
class GraspParams:
    """Per-object ranges of the expert's per-trial variation (each drawn uniformly per trial)."""

    width: float  # m, the object's width between the sticks
    symmetry: float  # rad, heading period of the object (pi/2 for a cube, 0 = round: keep heading)
    speed: tuple[float, float]  # m/s, travel speed
    hover: tuple[float, float]  # m, approach height of the tips above the table
    grasp_z: tuple[float, float]  # m, TCP height at the grasp
    wide: tuple[float, float]  # m, opening on the approach
    squeeze: tuple[float, float]  # m, commanded opening at the end of the close (below width: force)
    close_rate: tuple[float, float]  # m per control step of the opening during the close
    offset: float  # m, max approach offset from the object centre (per axis)
    lift_z: tuple[float, float]  # m, TCP height to lift to
    lift_speed: tuple[float, float]  # m/s
    gain: tuple[float, float] = (0.5, 0.9)  # of the actuation-error compensation near the object



APPROACH, DESCEND, CLOSE, LIFT = range(4)


@dataclass
class _Trial:
    speed: float
    hover: float
    grasp_z: float
    wide: float
    squeeze: float
    close_rate: float
    offset: np.ndarray
    lift_z: float
    lift_speed: float
    target: np.ndarray
    gain: float
    command: np.ndarray
    yaw: float = 0.0
    opening: float = 0.0
    phase: int = APPROACH
    hold: int = 0


class GraspExpert(ScriptedExpert):
    """Approach above the object, descend, close at a limited rate, lift; re-approach after a miss or
    a drop. Feedback on the observed object pose throughout."""

    name = "grasp_expert"

    def __init__(self, obs_layout, act_layout, params: GraspParams):
        super().__init__(obs_layout, act_layout)
        self.params = params

    def new_trial(self, rng: np.random.Generator, obs: dict[str, np.ndarray]) -> _Trial:
        p = self.params
        u = lambda r: float(rng.uniform(*r))  # noqa: E731
        return _Trial(speed=u(p.speed), hover=u(p.hover), grasp_z=u(p.grasp_z), wide=u(p.wide),
                      squeeze=u(p.squeeze), close_rate=u(p.close_rate),
                      offset=rng.uniform(-p.offset, p.offset, 2), lift_z=u(p.lift_z),
                      lift_speed=u(p.lift_speed), target=obs["ee_pos"].copy(), opening=p.wide[1],
                      gain=u(p.gain), command=obs["ee_pos"].copy())

    def act_one(self, s: _Trial, obs: dict[str, np.ndarray]) -> np.ndarray:
        p, dt = self.params, 1.0 / 20
        ee, obj = obs["ee_pos"], obs["object_pos"]
        if s.phase in (APPROACH, DESCEND):
            if p.symmetry > 0:
                # the symmetric equivalent nearest the current heading: no flip at +-45 degrees
                s.yaw += fold_yaw(quat.yaw_of(obs["object_quat"]) - s.yaw, p.symmetry)
            xy = obj[:2] + s.offset
        if s.phase == APPROACH:
            s.opening = s.wide
            goal = np.array([*xy, max(s.hover, ee[2]) if np.linalg.norm(ee[:2] - xy) > 0.01 else s.hover])
            s.target = step_towards(s.target, goal, s.speed * dt)
            if np.linalg.norm(ee[:2] - xy) < 0.002 and abs(ee[2] - s.hover) < 0.005:
                s.phase = DESCEND
        elif s.phase == DESCEND:
            s.target = step_towards(s.target, np.array([*xy, s.grasp_z]), s.speed * dt)
            if ee[2] < s.grasp_z + 0.002:
                s.phase = CLOSE
        elif s.phase == CLOSE:
            s.opening = max(s.squeeze, s.opening - s.close_rate)
            if s.opening <= s.squeeze:
                s.hold += 1
                if obs["opening"][0] < 0.3 * p.width:  # closed on nothing: missed
                    s.phase, s.hold = APPROACH, 0
                elif s.hold >= 2:
                    s.phase, s.hold = LIFT, 0
        elif s.phase == LIFT:
            s.target = step_towards(s.target, np.array([*s.target[:2], s.lift_z]), s.lift_speed * dt)
            if ee[2] - obj[2] > 0.012 or obs["opening"][0] < 0.3 * p.width:  # dropped
                s.phase = APPROACH
        command = s.target.copy()
        if s.phase != APPROACH:
            # The actuation error persists between steps: estimate it from where the TCP went against
            # where it was sent, and send the next target against it (in the table plane).
            command[:2] -= s.gain * (ee[:2] - s.command[:2])
        s.command = command
        return action(command, s.yaw, s.opening)
