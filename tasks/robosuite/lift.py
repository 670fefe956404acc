"""Lift: robosuite's own Lift (Panda, a 4 cm cube on the table) under this project's protocol.

Success: robosuite's `Lift._check_success` (the cube's centre more than 4 cm above the table top),
checked after every control step. Time limit: MAX_STEPS control steps (4 s at 20 Hz).

Placements: the cube's (x, y, heading) from the table centre, uniform in the box below (robosuite's own
sampler draws x, y in +-3 cm and any heading); the 16 initial conditions are a 4 x 4 grid over it with
spread headings. Noise: the NoiseModel below (placement jitter, sensor noise, AR(1) actuation noise on
the target pose and opening), plus robosuite's robot initialization noise (START_JOINT_NOISE rad per
joint), all drawn from the trial's seed.

Calibration (the real protocol, 16 x 3 trials on evaluation seed 1, data seed 0: `python -m benchmark run
calibration`; K = 15, q = 0.95 from `diagnose Lift --num-demos 50`, fixed before any CCIL agent was
evaluated), successes of 48, training seeds 0 / 1:

    policy steps            3000 (the default)    24000 (paper.toml; from BC's loss curve)
    expert                  48 (eval seed 0)      48
    BC at 3 demos                 -               3 / 9
    BC at 5 demos           12 / 16               29 / 20
    BC at 50 demos          45 / 47               44 / 37
    NoiseBC at 50 demos     46                    43
    CCIL at 50 demos        44                    39    (2080 of 2190 labels kept)

BC's training loss at 50 demos (seed 0, `train --curve`): 0.21 at 3000 steps, 0.036 at 12,000, flat
from 19,200 (0.0132; 0.0135 at 24,000), hence 24,000. Trained that long, BC at 5 demos is no longer well
below the expert (29/48 on seed 0), so the ablation starts at 3 demos. Lift is the easy control task
of the family: BC at 50 demos is near the ceiling.

Versions: 1 first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tasks import quat
from tasks.noise import NoiseModel
from tasks.placement import grid_initial_conditions
from tasks.robosuite.task import RobosuiteTask
from tasks.scripted import ScriptedExpert, action, fold_yaw, step_towards

MAX_STEPS = 80
PLACE_LOW = np.array([-0.08, -0.08, -np.pi / 4])
PLACE_HIGH = np.array([0.08, 0.08, np.pi / 4])
NOISE = NoiseModel(
    sensor_pos=0.001, sensor_rot=0.01, sensor_opening=0.0005,
    actuation_pos=0.004, actuation_rot=0.03, actuation_opening=0.002, actuation_corr=0.7,
    placement_pos=0.003, placement_yaw=0.1, start_pos=0.0)


class Lift(RobosuiteTask):
    name = "Lift"
    version = 1
    env_name = "Lift"
    object_name = "cube"
    max_steps = MAX_STEPS
    default_num_demos = 50
    noise = NOISE
    place_low, place_high = PLACE_LOW, PLACE_HIGH
    initial_conditions = grid_initial_conditions((-0.06, -0.02, 0.02, 0.06), (-0.06, -0.02, 0.02, 0.06),
                                                 yaw_span=np.pi / 4 * 0.9)

    def make_expert(self) -> LiftExpert:
        return LiftExpert(self.obs_layout, self.act_layout)


APPROACH, DESCEND, CLOSE, LIFT = range(4)


@dataclass
class _Trial:
    speed: float
    hover: float  # m above the cube's centre
    grasp_dz: float  # m, grip site below the cube's centre at the grasp
    lift_z: float  # m, grip-site height to lift to (world)
    target: np.ndarray
    yaw: float = 0.0
    phase: int = APPROACH
    hold: int = 0


class LiftExpert(ScriptedExpert):
    """Approach above the cube, descend, close, lift; re-approach after a miss or a drop. Feedback on the
    observed cube pose throughout."""

    name = "lift_expert"

    def new_trial(self, rng: np.random.Generator, obs: dict[str, np.ndarray]) -> _Trial:
        return _Trial(speed=float(rng.uniform(0.25, 0.35)), hover=float(rng.uniform(0.05, 0.08)),
                      grasp_dz=float(rng.uniform(0.0, 0.008)), lift_z=float(rng.uniform(0.92, 0.96)),
                      target=obs["ee_pos"].copy())

    def act_one(self, s: _Trial, obs: dict[str, np.ndarray]) -> np.ndarray:
        dt = 1.0 / 20
        ee, cube = obs["ee_pos"], obs["object_pos"]
        opening = 0.08
        if s.phase in (APPROACH, DESCEND):
            # the cube face nearest the current heading: no flip at +-45 degrees
            s.yaw += fold_yaw(quat.yaw_of(obs["object_quat"]) - s.yaw, np.pi / 2)
        if s.phase == APPROACH:
            goal = np.array([*cube[:2], cube[2] + s.hover])
            s.target = step_towards(s.target, goal, s.speed * dt)
            if np.linalg.norm(ee[:2] - cube[:2]) < 0.006 and abs(ee[2] - goal[2]) < 0.02:
                s.phase = DESCEND
        elif s.phase == DESCEND:
            s.target = step_towards(s.target, np.array([*cube[:2], cube[2] - s.grasp_dz]), s.speed * dt)
            if ee[2] < cube[2] - s.grasp_dz + 0.006:
                s.phase = CLOSE
        if s.phase == CLOSE:
            opening = 0.0
            s.hold += 1
            if s.hold >= 10:
                s.phase, s.hold = (APPROACH, 0) if obs["opening"][0] < 0.02 else (LIFT, 0)
        elif s.phase == LIFT:
            opening = 0.0
            s.target = step_towards(s.target, np.array([*s.target[:2], s.lift_z]), s.speed * dt)
            if obs["opening"][0] < 0.02 or ee[2] - cube[2] > 0.03:  # closed on nothing, or dropped
                s.phase = APPROACH
        return action(s.target, s.yaw, opening)
