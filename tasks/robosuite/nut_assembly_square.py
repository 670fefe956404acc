"""NutAssemblySquare: robosuite's own NutAssemblySquare (Panda, the square nut onto its square peg).

The nut (a 9 cm square ring with a handle) is grasped by its handle, carried 30-40 cm, turned square to
the peg and lowered over it: the ring's hole leaves about 7 mm per side around the 3.2 cm peg when square,
almost nothing at 45 degrees.

Success: robosuite's `NutAssembly._check_success` (the nut's centre within 3 cm of the peg's axis in x
and y, below 5 cm above the table top, and the grip site more than about 4 cm from the nut's centre),
checked after every control step. Time limit: MAX_STEPS control steps (12 s at 20 Hz).

Placements: the nut's (x, y, heading) from the table centre, uniform in the box below (robosuite's own
sampler: x in [-0.115, -0.11], y in [0.11, 0.225], any heading); heading 0 (and the observed `object_quat`
identity) is the handle pointing at the robot, so that the grasped nut reaches the peg with the handle on
the robot's side (with it on the far side the Panda reaches its workspace edge). The 16 initial
conditions are a 4 x 4 grid over it with spread headings. Extra observation: `peg_pos`, the square peg's position (fixed in
robosuite's scene; observed with sensor noise). Noise: the NoiseModel below plus robosuite's robot
initialization noise, all drawn from the trial's seed.

Calibration (the real protocol, 16 x 3 trials on evaluation seed 1, data seed 0: `python -m benchmark run
calibration`; K = 14, q = 0.95 from `diagnose NutAssemblySquare --num-demos 80`: local Lipschitz p97.5
14.2, label bound p97.5 35 and max 119, fixed before any CCIL agent was evaluated), successes of 48,
training seeds 0 / 1:

    policy steps            3000 (the default)    24000 (paper.toml; from BC's loss curve)
    expert                  41 (eval seed 0)      42     (failures: time-outs after a missed grasp, or
                                                         a nut pushed off the peg's axis)
    BC at 10 demos          25 / 19               16 / 20
    BC at 80 demos          18 /  4               35 / 37
    NoiseBC at 80 demos     19                    24
    CCIL at 80 demos        33                    41     (12457 of 13113 labels kept)

At 3000 steps BC got worse with more data: its training loss at 80 demos (13,113 transitions) was
1.00 / 0.89 against 0.18 / 0.20 at 10. BC's loss curve at 80 demos (seed 0, `train --curve`): 1.00 at
3000 steps, 0.39 at 12,000, 0.235 at 24,000, still falling slowly (6% over the last 2400 steps); 24,000
steps is where the paper study trains it, and there BC gains 19 and 17 of 48 from 10 to 80 demos.

Versions: 1 first.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tasks import quat
from tasks.noise import NoiseModel
from tasks.placement import grid_initial_conditions
from tasks.robosuite.task import RobosuiteTask
from tasks.scripted import ScriptedExpert, action, fold_yaw, step_towards

MAX_STEPS = 240
PLACE_LOW = np.array([-0.15, 0.08, -np.pi / 3])
PLACE_HIGH = np.array([-0.07, 0.2, np.pi / 3])
HANDLE = 0.054  # m from the nut's centre along its x axis (robosuite's square-nut.xml)
NOISE = NoiseModel(
    sensor_pos=0.001, sensor_rot=0.01, sensor_opening=0.0005,
    actuation_pos=0.003, actuation_rot=0.015, actuation_opening=0.002, actuation_corr=0.7,
    placement_pos=0.003, placement_yaw=0.1, start_pos=0.0)


class NutAssemblySquare(RobosuiteTask):
    name = "NutAssemblySquare"
    version = 1
    env_name = "NutAssemblySquare"
    object_name = "SquareNut"
    max_steps = MAX_STEPS
    default_num_demos = 80
    noise = NOISE
    z_offset = 0.02  # robosuite's own drop height for the nuts
    object_yaw = np.pi  # heading 0: the handle points at the robot (reachable over the peg)
    place_low, place_high = PLACE_LOW, PLACE_HIGH
    initial_conditions = grid_initial_conditions((-0.14, -0.12, -0.10, -0.08), (0.09, 0.123, 0.157, 0.19),
                                                 yaw_span=np.pi / 3 * 0.9)
    extra_obs = (("peg_pos", 3, "position"),)

    def extra_observation(self, env) -> np.ndarray:
        return env.sim.data.body_xpos[env.peg1_body_id]

    def make_expert(self) -> NutExpert:
        return NutExpert(self.obs_layout, self.act_layout)


APPROACH, DESCEND, CLOSE, LIFT, CARRY, LOWER = range(6)
GAIN = 0.1  # per step, of the integral correction of the arm's steady tracking error
NEAR = 0.04  # m: the correction integrates only this close to the goal (no wind-up while travelling)
GRASP_DZ = 0.012  # m, grip site above the nut's centre at the grasp
PEG_TOP = 0.1  # m, the peg's top above its body origin (robosuite's pegs_arena.xml)


@dataclass
class _Trial:
    speed: float
    hover: float  # m above the handle
    carry_z: float  # m, grip-site height while carrying (world)
    target: np.ndarray  # where the grip site should go
    bias: np.ndarray = field(default_factory=lambda: np.zeros(3))  # command - target
    yaw: float = 0.0
    phase: int = APPROACH
    hold: int = 0


class NutExpert(ScriptedExpert):
    """Approach above the handle, descend, close, lift; carry the nut's centre above the peg while turning
    it square to the peg; lower it over the peg. Feedback on the observed nut pose throughout, with an
    integral correction of the arm's steady tracking error near each goal; re-approach after a miss or a
    drop."""

    name = "nut_expert"

    def new_trial(self, rng: np.random.Generator, obs: dict[str, np.ndarray]) -> _Trial:
        return _Trial(speed=float(rng.uniform(0.3, 0.4)), hover=float(rng.uniform(0.05, 0.08)),
                      carry_z=float(rng.uniform(1.04, 1.07)), target=obs["ee_pos"].copy())

    def act_one(self, s: _Trial, obs: dict[str, np.ndarray]) -> np.ndarray:
        dt = 1.0 / 20
        ee, nut, peg = obs["ee_pos"], obs["object_pos"], obs["peg_pos"]
        nut_yaw = quat.yaw_of(obs["object_quat"])
        handle = nut[:2] - HANDLE * np.array([np.cos(nut_yaw), np.sin(nut_yaw)])  # object_yaw = pi
        opening = 0.08
        error = s.target - ee  # what the arm has not reached
        if s.phase in (APPROACH, DESCEND):
            # fingers across the handle: the gripper's closing axis along the nut's y axis
            s.yaw = fold_yaw(nut_yaw, np.pi)
        if s.phase == APPROACH:
            goal = np.array([*handle, nut[2] + s.hover])
            s.target = step_towards(s.target, goal, s.speed * dt)
            if np.linalg.norm(ee[:2] - handle) < 0.004 and abs(ee[2] - goal[2]) < 0.02:
                s.phase, s.hold = DESCEND, 0
        elif s.phase == DESCEND:
            # slower, centring on the handle; close once there. The grip site stops GRASP_DZ above the nut's
            # centre (lower, the fingertips drag on the table).
            s.target = step_towards(s.target, np.array([*handle, nut[2] + GRASP_DZ]), 0.5 * s.speed * dt)
            error[:2] = handle - ee[:2]
            s.hold += 1
            if ee[2] < nut[2] + GRASP_DZ + 0.006 and (np.linalg.norm(error[:2]) < 0.006 or s.hold > 25):
                s.phase, s.hold = CLOSE, 0
        if s.phase == CLOSE:
            opening = 0.0
            s.hold += 1
            if s.hold >= 12:
                s.phase, s.hold = (APPROACH, 0) if obs["opening"][0] < 0.02 else (LIFT, 0)
        elif s.phase in (LIFT, CARRY, LOWER):
            opening = 0.0
            if obs["opening"][0] < 0.02 or ee[2] - nut[2] > 0.03:  # closed on nothing, or dropped
                s.phase = APPROACH
            elif s.phase == LIFT:
                s.target = step_towards(s.target, np.array([*s.target[:2], s.carry_z]), s.speed * dt)
                if ee[2] > s.carry_z - 0.05:  # the arm sags under the nut: the bias takes it up
                    s.phase, s.hold = CARRY, 0
            else:
                # turn the nut square to the peg (nearest quarter turn); the grip site goes where the nut's
                # centre is over the peg, and the nut's own offset from the peg is integrated near it
                s.yaw += 0.3 * fold_yaw(-nut_yaw, np.pi / 2)
                off = float(np.linalg.norm(peg[:2] - nut[:2]))
                s.hold = s.hold + 1 if off < 0.006 else 0
                if s.phase == CARRY and s.hold >= 2:  # settled over the peg
                    s.phase = LOWER
                elif s.phase == LOWER and off > 0.02:  # pushed off the peg's axis: back up, centre again
                    s.phase = CARRY
                goal = np.array([*(ee[:2] + peg[:2] - nut[:2]), s.carry_z if s.phase == CARRY else ee[2] - 0.05])
                speed = s.speed if off > 0.03 else 0.5 * s.speed  # slow down near the peg: no overshoot
                s.target[:2] = step_towards(s.target[:2], goal[:2], speed * dt)
                # fast down to just above the peg's top, then slowly over it
                down = s.speed if nut[2] > peg[2] + PEG_TOP + 0.03 else 0.4 * s.speed
                s.target[2] = step_towards(s.target[2:], goal[2:], down * dt)[0]
                error[:2] = peg[:2] - nut[:2]
        near = np.linalg.norm(error) < NEAR
        s.bias = np.clip(s.bias + GAIN * error * near, -0.05, 0.05)
        return action(s.target + s.bias, s.yaw, opening)
