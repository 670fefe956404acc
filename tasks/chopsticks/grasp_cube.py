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

import numpy as np

from tasks.chopsticks.grasp import GraspParams, GraspTask
from tasks.noise import NoiseModel
from tasks.placement import grid_initial_conditions

CUBE_HALF = 0.005  # m (a 1 cm cube)
CUBE_MASS = 0.002  # kg
MAX_STEPS = 100  # 5 s
PLACE_LOW = np.array([-0.08, -0.08, -np.pi / 4])
PLACE_HIGH = np.array([0.08, 0.08, np.pi / 4])
NOISE = NoiseModel(
    sensor_pos=0.0005, sensor_rot=0.01, sensor_opening=0.0003,
    actuation_pos=0.004, actuation_rot=0.04, actuation_opening=0.002, actuation_corr=0.7,
    placement_pos=0.003, placement_yaw=0.1, start_pos=0.01)

CUBE_GRASP = GraspParams(
    width=2 * CUBE_HALF, symmetry=np.pi / 2, speed=(0.08, 0.14), hover=(0.025, 0.04), grasp_z=(0.001, 0.003),
    wide=(0.02, 0.026), squeeze=(-0.006, -0.002), close_rate=(0.002, 0.004), offset=0.001,
    lift_z=(0.05, 0.06), lift_speed=(0.06, 0.1))


class GraspCube(GraspTask):
    name = "GraspCube"
    version = 3
    max_steps = MAX_STEPS
    default_num_demos = 500
    noise = NOISE
    rest_height = CUBE_HALF
    place_low, place_high = PLACE_LOW, PLACE_HIGH
    grasp = CUBE_GRASP
    initial_conditions = grid_initial_conditions((-0.06, -0.02, 0.02, 0.06), (-0.06, -0.02, 0.02, 0.06),
                                                 yaw_span=np.pi / 4 * 0.9)

    def worldbody_xml(self) -> str:
        h = CUBE_HALF
        return f'''<body name="object">
      <freejoint name="object"/>
      <geom name="cube" type="box" size="{h} {h} {h}" mass="{CUBE_MASS}" rgba="0.2 0.45 0.8 1"/>
    </body>'''

