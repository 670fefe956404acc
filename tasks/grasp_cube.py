"""GraspCube: pick up a 1 cm cube and hold it at least 3 cm above the table.

Success (checked after every control step on the true state): the cube's centre is at least
LIFT_HEIGHT above its resting height, and both sticks touch it (held, not flung). Time limit:
MAX_STEPS control steps (5 s at 20 Hz).

Versions: 1 first; 2 actuation noise doubled (the expert fails sometimes); 3 faster harness arithmetic
(same physics, other float rounding); the expert compensates the persisting actuation error near the
object and keeps its heading near the cube's nearest face.

Placements: (x, y, heading) uniform in the workspace box below; the 16 initial conditions are a 4 x 4
grid over it with spread headings. Noise: the NoiseModel below (magnitudes in tasks.noise); raise them in
a new task version.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from tasks import quat
from tasks.noise import NoiseModel
from tasks.scripted import ScriptedExpert, action, fold_yaw, step_towards
from tasks.task import Task, contact_bodies, grid_initial_conditions, place_free_body

CUBE_HALF = 0.005  # m (a 1 cm cube)
CUBE_MASS = 0.002  # kg
LIFT_HEIGHT = 0.03  # m above the resting height
MAX_STEPS = 100  # 5 s
PLACE_LOW = np.array([-0.08, -0.08, -np.pi / 4])
PLACE_HIGH = np.array([0.08, 0.08, np.pi / 4])
NOISE = NoiseModel(
    sensor_pos=0.0005, sensor_rot=0.01, sensor_opening=0.0003,
    actuation_pos=0.004, actuation_rot=0.04, actuation_opening=0.002, actuation_corr=0.7,
    placement_pos=0.003, placement_yaw=0.1, start_pos=0.01)


class GraspCube(Task):
    name = "GraspCube"
    version = 3
    max_steps = MAX_STEPS
    default_num_demos = 500
    noise = NOISE
    initial_conditions = grid_initial_conditions((-0.06, -0.02, 0.02, 0.06), (-0.06, -0.02, 0.02, 0.06),
                                                 yaw_span=np.pi / 4 * 0.9)

    def worldbody_xml(self) -> str:
        h = CUBE_HALF
        return f'''<body name="object">
      <freejoint name="object"/>
      <geom name="cube" type="box" size="{h} {h} {h}" mass="{CUBE_MASS}" rgba="0.2 0.45 0.8 1"/>
    </body>'''

    def sample_placement(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(PLACE_LOW, PLACE_HIGH)

    def place(self, model: mujoco.MjModel, data: mujoco.MjData, placement: np.ndarray,
              rng: np.random.Generator) -> None:
        x, y, yaw = placement + np.array([self.noise.placement_pos] * 2 + [self.noise.placement_yaw]) \
            * rng.standard_normal(3)
        place_free_body(model, data, "object", x, y, CUBE_HALF, yaw)

    def is_success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        body = self.body_id("object")
        lifted = data.xpos[body][2] - CUBE_HALF >= LIFT_HEIGHT
        return bool(lifted and held(model, data, body, (self.body_id("stick_l"), self.body_id("stick_r"))))

    def make_expert(self) -> GraspExpert:
        return GraspExpert(self.obs_layout, self.act_layout, CUBE_GRASP)


def held(model: mujoco.MjModel, data: mujoco.MjData, body: str | int,
         stick_ids: tuple[int, int] | None = None) -> bool:
    """Both sticks touch the body (a name or an id). Pass the sticks' body ids when calling every step:
    MuJoCo's named lookups cost about as much as the check."""
    body_id = model.body(body).id if isinstance(body, str) else body
    if stick_ids is None:
        stick_ids = (model.body("stick_l").id, model.body("stick_r").id)
    return set(stick_ids) <= contact_bodies(model, data, body_id)


# ---- the scripted expert (shared with GraspCoin, which passes its own GraspParams) ---------------------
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


CUBE_GRASP = GraspParams(
    width=2 * CUBE_HALF, symmetry=np.pi / 2, speed=(0.08, 0.14), hover=(0.025, 0.04), grasp_z=(0.001, 0.003),
    wide=(0.02, 0.026), squeeze=(-0.006, -0.002), close_rate=(0.002, 0.004), offset=0.001,
    lift_z=(0.05, 0.06), lift_speed=(0.06, 0.1))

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
