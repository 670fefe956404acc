"""GearInsertion: grasp a small gear from its feeder and insert its axle into a board's hole (0.2 mm gap).

The gear (0.7 g) is a disc (radius 7 mm, 3.5 mm thick) with an axle (radius 2.4 mm) protruding 8 mm
below it. It starts standing upright in a feeder, its disc on three pins and its axle loosely between them
(2.1 mm gap), so that grasp, carry and insertion fit in a short episode (a gear lying flat would need a
half turn first).
The board (the mechanism the gear goes into) is a plate (radius 20 mm, 10 mm thick) with a hole of radius
2.6 mm: 0.2 mm radial clearance, as on the paper's robot, below a 2.5 mm 45-degree chamfer (the lead-in).

Success (true state, after every control step): the axle's bottom is at least INSERT_DEPTH below the
board's top surface (3 mm into the 0.2 mm-clearance bore, below the chamfer) and inside the hole, while
both sticks still touch the gear (a released gear that lands half over the hole falls in by itself). Time
limit: MAX_STEPS control steps (6 s at 20 Hz).

Placements are the feeder's (x, y), uniform in the left part of the workspace (the paper varies the
object's position); the board stands at BOARD_POS, jittered like the feeder by placement_pos. The 16
initial conditions are a 4 x 4 grid of feeder positions. Observation extra: `hole_pos`, the centre of the
hole's mouth. Noise magnitudes: NOISE below (change them only in a new task version).

Versions (expert and BC successes of 48 on eval seed 1, the calibration seed; BC with its default
hyperparameters, training seeds 0 / 1, data seed 0; "-": not measured):

| v | change | expert | BC 20 demos | BC 100 demos |
| --- | --- | --- | --- | --- |
| 2 | feeder of three pins, squeeze 6 mm below the disc's width | 45 (seed 0) | 0 | 0 |
| 3 | observed `object_quat` without the turn about the axle (`axle_tilt`) | 46 | - | 0 / 0 (bc v1) |
| 4 | stiff stick-rim contact, fixed board, 2.5 mm lead-in | 48 | 1 / 2 | 20 / 18 |

Why v4, measured: BC grasped the gear 1.5 mm (median; 4 mm at p90) off its diameter, and a gear squeezed on
a chord crept along the sticks (MuJoCo's soft friction: 0.1 mm per step at 2 mm off) until it fell out (32
of 35 lifted gears, v3, 100 demos). The expert made to grasp 2 mm off: 10/16 with v3's contact, 15/16 with
the stiff one (3.5 mm off: 5/16 and 15/16). With the creep gone (bc v1 from here on), BC carried the gear
but ended 5-10 mm from the hole placed anywhere on the right (0/48 at 100 demos, both seeds); with the
board fixed, 3 and 0 of 48, the axle landing 1-3 mm off the old 0.8 mm chamfer and the gear pushed out of
the sticks beside the hole; with the lead-in (v4), 0 / 0 at 20 demos and 9 / 6 at 100. The rest was BC's
input scaling: bc v1 standardised the quaternions, whose w has a spread of 4e-5 here (everything stays
upright), so a tilt of a few degrees sent the policy thousands of standard deviations out (an opening of
-0.8 m); bc v2 leaves quaternion parts unscaled (the table's v4 row).

Physics (measured; DESIGN.md has the first half): the hole is 16 convex mesh wedges (a primitive cannot
have a hole); the board's contacts are stiffer than the default (solref 0.002, solimp 0.99 0.999) so the
axle does not sink into the wall by more than the clearance, and its friction is low (0.3, priority 1 so
it wins over the gear's 1.0): board friction 1.0 jams, no chamfer fails 15% of aligned insertions.
The sticks lean outward at the bottom (hinged close together at the top), so on the disc's cylinder they
would pinch its top edge, where the contact normal is ill-defined: measured, the gear squirted out of the
grasp or rolled over in most trials. They touch the gear only through a smooth rim instead (`rim`, a
prolate ellipsoid that coincides with the disc's edge at its mid-plane and is flatter than a sphere
there, so a squeezed gear is stable against rolling out): held still, the gear stays within 0.5 degrees.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from tasks import quat
from tasks.chopsticks.grasp import held
from tasks.chopsticks.task import Task
from tasks.noise import NoiseModel
from tasks.scripted import ScriptedExpert, step_towards

# Gear (body origin: the disc's centre, z along the axle, which points down from the disc)
DISC_RADIUS, DISC_HALF = 0.007, 0.00175  # m
AXLE_RADIUS, AXLE_LENGTH = 0.0024, 0.008  # m
GEAR_MASS = 0.0007  # kg
RIM_HALF_HEIGHT = 0.010  # m, vertical semi-axis of the rim the sticks touch (see the module docstring)
# Board and hole
BOARD_THICKNESS, BOARD_RADIUS = 0.010, 0.020  # m
HOLE_RADIUS = 0.0026  # m: 0.2 mm radial clearance around the axle
CHAMFER = 0.0025  # m, 45 degrees, at the hole's mouth (the lead-in)
WEDGES = 16  # convex mesh wedges around the hole
# Feeder: three pins the gear's disc stands on at the start, its axle loosely between them (three point
# contacts; a tube of mesh wedges under the disc made 30 contacts and tripled the cost of every step)
FEEDER_HEIGHT, PIN_RADIUS, PIN_CIRCLE = 0.010, 0.001, 0.0055  # m
FEEDER_GAP = PIN_CIRCLE - PIN_RADIUS - AXLE_RADIUS  # m, how far the axle can move towards a pin

INSERT_DEPTH = 0.0055  # m: success depth of the axle's bottom below the board's top (3 mm into the bore)
MAX_STEPS = 120  # 6 s
FEEDER_LOW, FEEDER_HIGH = np.array([-0.08, -0.06]), np.array([-0.02, 0.06])
BOARD_POS = np.array([0.05, 0.0])  # the board (the mechanism) stands here, jittered by placement_pos
# Noise (std; m, rad): the actuation error on the hand's position is what made the expert's insertion hard
# with v2's 0.8 mm chamfer: expert success on 96 random placements against actuation_pos (the rest as
# below) 0.3 mm 96/96, 0.5 mm 93/96, 0.8 mm 74/96. placement_pos jitters the
# feeder and the board; the gear also rests anywhere in the feeder's gap, at any heading (placement_yaw is
# unused: the gear is round).
NOISE = NoiseModel(
    sensor_pos=0.0003, sensor_rot=0.01, sensor_opening=0.0003,
    actuation_pos=0.0005, actuation_rot=0.005, actuation_opening=0.0005, actuation_corr=0.7,
    placement_pos=0.002, placement_yaw=0.0, start_pos=0.01)

_BOARD_CONTACT = 'condim="4" friction="0.3 0.005 0.0001" priority="1" solref="0.002 1" solimp="0.99 0.999 0.001"'
_PIN = 'condim="4" friction="0.3 0.005 0.0001" priority="1" rgba="0.5 0.5 0.5 1"'
# Stiff, as the board's: MuJoCo's soft friction lets a squeezed gear creep along the sticks at a rate that grows with
# the grasp's offset from the disc's diameter (see the module docstring).
_STICK_RIM_PAIR = 'condim="4" friction="1 1 0.005 0.0001 0.0001" solref="0.002 1" solimp="0.99 0.999 0.001"'


def ring_wedges(prefix: str, r_in: float, r_out: float, height: float, chamfer: float, n: int,
                contact: str) -> tuple[str, str]:
    """MJCF (assets, geoms) of a ring standing on z = 0 as n convex mesh wedges: a polygonal hole of
    inradius r_in (so the narrowest gap is exact), outer inradius r_out, a 45-degree chamfer of depth
    `chamfer` at the top of the hole."""
    half = np.pi / n
    v_in, v_out, v_mouth = (r / np.cos(half) for r in (r_in, r_out, r_in + chamfer))
    assets, geoms = [], []
    for i in range(n):
        verts = []
        for a in ((2 * i - 1) * half, (2 * i + 1) * half):
            c, s = np.cos(a), np.sin(a)
            verts += [(v_in * c, v_in * s, 0.0), (v_out * c, v_out * s, 0.0), (v_out * c, v_out * s, height),
                      (v_in * c, v_in * s, height - chamfer), (v_mouth * c, v_mouth * s, height)]
        text = " ".join(f"{x:.7f}" for p in verts for x in p)
        assets.append(f'<mesh name="{prefix}{i}" vertex="{text}"/>')
        geoms.append(f'<geom name="{prefix}{i}" type="mesh" mesh="{prefix}{i}" {contact}/>')
    return "\n    ".join(assets), "\n      ".join(geoms)


def _initial_conditions() -> np.ndarray:
    """16 feeder positions (x, y): a 4 x 4 grid over the feeder's part of the workspace."""
    return np.array([(x, y) for y in (-0.05, -0.017, 0.017, 0.05) for x in (-0.075, -0.058, -0.042, -0.025)])


_BOARD = ring_wedges("board", HOLE_RADIUS, BOARD_RADIUS, BOARD_THICKNESS, CHAMFER, WEDGES, _BOARD_CONTACT)
_FEEDER = "\n      ".join(
    f'<geom name="pin{i}" type="capsule" size="{PIN_RADIUS}" {_PIN} fromto="{PIN_CIRCLE * np.cos(a):.6f} '
    f'{PIN_CIRCLE * np.sin(a):.6f} 0 {PIN_CIRCLE * np.cos(a):.6f} {PIN_CIRCLE * np.sin(a):.6f} '
    f'{FEEDER_HEIGHT - PIN_RADIUS}"/>' for i, a in enumerate(np.pi / 2 + np.arange(3) * 2 * np.pi / 3))


class GearInsertion(Task):
    name = "GearInsertion"
    version = 4  # see the module docstring's table
    max_steps = MAX_STEPS
    default_num_demos = 100
    noise = NOISE
    object_body = "gear"
    extra_obs = (("hole_pos", 3, "position"),)
    initial_conditions = _initial_conditions()

    def assets_xml(self) -> str:
        return _BOARD[0]

    def worldbody_xml(self) -> str:
        disc_mass = 0.75 * GEAR_MASS
        # Board and feeder are mocap bodies: placed per trial in data (the compiled model is shared).
        return f'''<body name="board" mocap="true" pos="0.05 0 0">
      {_BOARD[1]}
    </body>
    <body name="feeder" mocap="true" pos="-0.05 0 0">
      {_FEEDER}
    </body>
    <body name="gear" pos="-0.05 0 {FEEDER_HEIGHT + DISC_HALF}">
      <freejoint name="gear"/>
      <geom name="disc" type="cylinder" size="{DISC_RADIUS} {DISC_HALF}" mass="{disc_mass}" rgba="0.2 0.45 0.8 1"/>
      <geom name="axle" type="cylinder" size="{AXLE_RADIUS} {AXLE_LENGTH / 2}" pos="0 0 {-DISC_HALF - AXLE_LENGTH / 2}"
            mass="{GEAR_MASS - disc_mass}" rgba="0.3 0.55 0.9 1"/>
      <geom name="rim" type="ellipsoid" size="{DISC_RADIUS} {DISC_RADIUS} {RIM_HALF_HEIGHT}" mass="0"
            contype="0" conaffinity="0" group="3" rgba="0 0 0 0"/>
    </body>'''

    def contact_xml(self) -> str:
        # The sticks touch the gear only through its rim (see the module docstring).
        return "\n    ".join(f'<exclude body1="gear" body2="{s}"/>\n    <pair geom1="rim" geom2="{s}" {_STICK_RIM_PAIR}/>'
                               for s in ("stick_l", "stick_r"))

    def sample_placement(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(FEEDER_LOW, FEEDER_HIGH)

    def place(self, model: mujoco.MjModel, data: mujoco.MjData, placement: np.ndarray,
              rng: np.random.Generator) -> None:
        feeder, board = np.stack([placement[:2], BOARD_POS]) + self.noise.placement_pos * rng.standard_normal((2, 2))
        data.mocap_pos[model.body("feeder").mocapid[0]] = (*feeder, 0.0)
        data.mocap_pos[model.body("board").mocapid[0]] = (*board, 0.0)
        # The axle rests anywhere within the feeder's gap (up to 90% of it), at any heading.
        r = 0.9 * FEEDER_GAP * np.sqrt(rng.uniform())
        a, yaw = rng.uniform(-np.pi, np.pi, 2)
        adr = model.jnt_qposadr[model.body("gear").jntadr[0]]
        data.qpos[adr:adr + 3] = (feeder[0] + r * np.cos(a), feeder[1] + r * np.sin(a), FEEDER_HEIGHT + DISC_HALF)
        data.qpos[adr + 3:adr + 7] = quat.from_yaw(yaw)

    def extra_observation(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        return hole_mouth(model, data)

    def observed_object_quat(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        return axle_tilt(data.xmat[self.body_id("gear")])

    def is_success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        # Cached ids: this runs every control step, and MuJoCo's named lookups cost about as much as it.
        gear = self.body_id("gear")
        depth, lateral = insertion(model, data, gear, model.body_mocapid[self.body_id("board")])
        return bool(depth >= INSERT_DEPTH and lateral < HOLE_RADIUS
                    and held(model, data, gear, (self.body_id("stick_l"), self.body_id("stick_r"))))

    def make_expert(self) -> GearExpert:
        return GearExpert(self.obs_layout, self.act_layout)


def hole_mouth(model: mujoco.MjModel, data: mujoco.MjData, board_mocap: int | None = None) -> np.ndarray:
    """Centre of the hole's mouth (the board's top surface on the hole's axis)."""
    if board_mocap is None:
        board_mocap = model.body("board").mocapid[0]
    return data.mocap_pos[board_mocap] + np.array([0.0, 0.0, BOARD_THICKNESS])


def axle_tilt(xmat: np.ndarray) -> np.ndarray:
    """The gear's orientation without its turn about its own axle (which is not observable: the gear is
    round): the shortest rotation taking the vertical to the axle's direction, as (w, x, y, z)."""
    ax, ay, az = xmat[2], xmat[5], xmat[8]  # the body's z axis: the third column of the row-major matrix
    q = np.array([1.0 + az, -ay, ax, 0.0])  # (1 + z . a, z x a), normalised: half the angle between them
    return q / np.linalg.norm(q)


def insertion(model: mujoco.MjModel, data: mujoco.MjData, gear: int | None = None,
              board_mocap: int | None = None) -> tuple[float, float]:
    """(depth of the axle's bottom below the board's top, its distance from the hole's axis). Pass the
    gear's body id and the board's mocap id when calling every step."""
    if gear is None:
        gear = model.body("gear").id
    bottom = data.xpos[gear] - data.xmat[gear].reshape(3, 3)[:, 2] * (DISC_HALF + AXLE_LENGTH)
    mouth = hole_mouth(model, data, board_mocap)
    return float(mouth[2] - bottom[2]), float(np.hypot(*(bottom[:2] - mouth[:2])))


# ---- the scripted expert ---------------------------------------------------------------------------
APPROACH, DESCEND, CLOSE, LIFT, CARRY, INSERT = range(6)
DT = 1.0 / 20  # s per control step
# m: opening on the approach; commanded at the grasp, 6 mm below the disc's width, so the servos squeeze:
# with 2 mm the gear slipped up in the grasp when the axle rubbed on the hole's wall (4% jammed)
WIDE, SQUEEZE = 0.022, 0.008
CLOSE_RATE = 0.002  # m of opening per control step (a fast close knocks the gear over in its feeder)
SMOOTHING = 0.2  # weight of a new reading in the held gear's smoothed offset and tilt
TILT_GAIN = 0.3  # per step: the hand turns by this fraction of the gear's smoothed tilt
GATE, GATE_STEPS = 0.0004, 6  # m, steps: enter the hole when seen within GATE of it, or after GATE_STEPS


@dataclass
class _Trial:
    speed: float  # m/s, travel
    hover: float  # m, TCP height above the grasp height on the approach
    grasp_dz: float  # m, TCP height above the disc's bottom at the grasp
    carry: float  # m, clearance of the axle's bottom above the board on the carry
    insert_speed: float  # m/s
    target: np.ndarray  # commanded TCP position
    opening: float = WIDE
    phase: int = APPROACH
    t: int = 0  # control steps in this phase
    n_gear: int = 0
    gear: np.ndarray | None = None  # running mean of the resting gear's position
    n_hole: int = 0
    hole: np.ndarray | None = None  # running mean of the (static) hole position
    offset: np.ndarray | None = None  # smoothed axle-bottom position relative to the observed TCP
    tilt: np.ndarray = field(default_factory=lambda: np.zeros(3))  # smoothed rotation vector, axle -> vertical
    rotvec: np.ndarray = field(default_factory=lambda: np.zeros(3))  # commanded hand orientation
    waited: int = 0  # steps held at the hole's mouth by the gate


class GearExpert(ScriptedExpert):
    """Approach the gear, descend, close at a limited rate, lift, carry the axle over the hole, insert.

    Feedback on the observation alone: static quantities (the resting gear, the hole) are running means of
    their noisy readings; once held, the axle's bottom (from the gear's observed pose) is tracked relative
    to the observed TCP, the hand is placed so that the axle, not the hand, is over the hole, and turned so
    that the axle is vertical. It enters the hole when it sees the axle over it, backs up and retries when
    the axle lands on the board beside the hole, and grasps again when it loses the gear."""

    name = "gear_expert"

    def new_trial(self, rng: np.random.Generator, obs: dict[str, np.ndarray]) -> _Trial:
        u = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
        return _Trial(speed=u(0.08, 0.12), hover=u(0.02, 0.035), grasp_dz=u(0.0003, 0.0008),
                      carry=u(0.005, 0.01), insert_speed=u(0.015, 0.025), target=obs["ee_pos"].copy())

    def act_one(self, s: _Trial, obs: dict[str, np.ndarray]) -> np.ndarray:
        gear, hole, ee = obs["object_pos"], obs["hole_pos"], obs["ee_pos"]
        s.n_hole += 1
        s.hole = hole.copy() if s.hole is None else s.hole + (hole - s.hole) / s.n_hole
        s.t += 1
        axis = quat.to_matrix(obs["object_quat"])[:, 2]
        if s.phase > LIFT and np.linalg.norm(gear - ee) > 0.012:  # lost the gear: grasp it again
            self._restart(s)
        if s.phase <= DESCEND:
            s.n_gear += 1
            s.gear = gear.copy() if s.gear is None else s.gear + (gear - s.gear) / s.n_gear
        else:
            d = gear - axis * (DISC_HALF + AXLE_LENGTH) - ee
            s.offset = d if s.offset is None else s.offset + SMOOTHING * (d - s.offset)
            s.tilt = s.tilt + SMOOTHING * (np.cross(axis, [0.0, 0.0, 1.0]) - s.tilt)
        grasp_z = s.gear[2] - DISC_HALF + s.grasp_dz
        if s.phase == APPROACH:
            goal = np.array([*s.gear[:2], grasp_z + s.hover])
            s.target = step_towards(s.target, goal, s.speed * DT)
            if np.linalg.norm(goal - s.target) < 1e-4:
                self._next(s)
        elif s.phase == DESCEND:
            goal = np.array([*s.gear[:2], grasp_z])
            s.target = step_towards(s.target, goal, 0.04 * DT)
            if np.linalg.norm(goal - s.target) < 1e-4 and s.t > 3:
                self._next(s)
        elif s.phase == CLOSE:
            s.opening = max(SQUEEZE, s.opening - CLOSE_RATE)
            if s.t >= 3 + (WIDE - SQUEEZE) / CLOSE_RATE:
                self._next(s)
        elif s.phase == LIFT:
            goal = np.array([*s.target[:2], s.hole[2] + s.carry + AXLE_LENGTH + s.grasp_dz])
            s.target = step_towards(s.target, goal, 0.06 * DT)
            if s.target[2] > grasp_z + 0.006 and gear[2] < s.gear[2] + 0.002:  # the gear stayed behind
                self._restart(s)
            elif abs(goal[2] - s.target[2]) < 1e-4:
                self._next(s)
        elif s.phase == CARRY:
            goal = np.array([*(s.hole[:2] - s.offset[:2]), s.target[2]])
            s.target = step_towards(s.target, s.target + 0.5 * (goal - s.target), s.speed * DT)
            if np.linalg.norm(goal - s.target) < 2e-4 and s.t > 10:
                self._next(s)
        else:
            self._insert(s, ee + s.offset)
        if s.phase >= CARRY:  # turn the hand so that the held gear's axle is vertical
            s.rotvec = s.rotvec + TILT_GAIN * s.tilt
        return np.concatenate([s.target, quat.from_rotvec(s.rotvec), [s.opening]])

    @staticmethod
    def _insert(s: _Trial, tip: np.ndarray) -> None:
        """Descend with the axle's bottom (`tip`, this step's reading) over the hole."""
        xy = s.hole[:2] - s.offset[:2]
        z = s.target[2] - s.insert_speed * DT
        at_mouth = tip[2] > s.hole[2] + 0.0005 and s.target[2] + s.offset[2] < s.hole[2] + 0.001
        if at_mouth and np.linalg.norm(tip[:2] - s.hole[:2]) > GATE and s.waited < GATE_STEPS:
            # The actuation error persists for a few control steps: wait for a moment when it is small.
            z, s.waited = s.target[2], s.waited + 1
        s.target = step_towards(s.target, np.array([*xy, z]), 0.002)
        if tip[2] > s.hole[2] - CHAMFER and s.target[2] + s.offset[2] < tip[2] - 0.002:
            # Pressing on the board beside the hole: back up to the mouth and try again.
            s.target[2] = s.hole[2] + 0.001 - s.offset[2]
            s.waited = 0

    @staticmethod
    def _next(s: _Trial) -> None:
        s.phase += 1
        s.t = 0

    @staticmethod
    def _restart(s: _Trial) -> None:
        s.phase, s.t, s.opening = APPROACH, 0, WIDE
        s.n_gear, s.gear, s.offset = 0, None, None
        s.tilt, s.rotvec, s.waited = np.zeros(3), np.zeros(3), 0
