"""GraspCoin: pick up a coin (28 mm diameter, 3 mm thick) lying flat, and hold it 3 cm above the table.

Success (true state, after every control step): the coin's centre is at least LIFT_HEIGHT above its
resting height and both sticks touch it. Time limit: MAX_STEPS control steps (5 s at 20 Hz).

The coin is thin and round: the rounded stick tips ride over its edge unless they are pressed about
1 mm below the table surface and closed at a limited rate (measured, DESIGN.md); the expert does both.
Versions: 1 first; 2 actuation noise doubled (the expert fails sometimes); 3 faster harness arithmetic
(same physics, other float rounding); the expert compensates the persisting actuation error;
4 headings within +-90 degrees (no quaternion sign flip in the observation).

Placements: (x, y, heading) uniform in the box below (the heading only matters for the coin's texture:
it is round). Noise magnitudes: NOISE below.
"""

from __future__ import annotations

import numpy as np

from tasks.chopsticks.grasp import GraspParams, GraspTask
from tasks.noise import NoiseModel
from tasks.placement import grid_initial_conditions

COIN_RADIUS = 0.014  # m
COIN_HALF_THICKNESS = 0.0015  # m
COIN_MASS = 0.007  # kg
MAX_STEPS = 100  # 5 s
# Headings within +-90 degrees: the coin is round, and a heading near 180 degrees would put the observed
# quaternion (w >= 0) at its sign flip, a discontinuity in a policy's input for nothing.
PLACE_LOW = np.array([-0.07, -0.07, -np.pi / 2])
PLACE_HIGH = np.array([0.07, 0.07, np.pi / 2])
NOISE = NoiseModel(
    sensor_pos=0.0005, sensor_rot=0.01, sensor_opening=0.0003,
    actuation_pos=0.003, actuation_rot=0.03, actuation_opening=0.002, actuation_corr=0.7,
    placement_pos=0.003, placement_yaw=0.1, start_pos=0.01)

COIN_GRASP = GraspParams(
    width=2 * COIN_RADIUS, symmetry=0.0, speed=(0.08, 0.14), hover=(0.025, 0.04),
    grasp_z=(-0.0015, -0.0007), wide=(0.036, 0.042), squeeze=(0.016, 0.02), close_rate=(0.0015, 0.0025),
    offset=0.001, lift_z=(0.05, 0.06), lift_speed=(0.05, 0.08))


class GraspCoin(GraspTask):
    name = "GraspCoin"
    version = 4
    max_steps = MAX_STEPS
    default_num_demos = 200
    noise = NOISE
    rest_height = COIN_HALF_THICKNESS
    place_low, place_high = PLACE_LOW, PLACE_HIGH
    grasp = COIN_GRASP
    initial_conditions = grid_initial_conditions((-0.05, -0.017, 0.017, 0.05), (-0.05, -0.017, 0.017, 0.05),
                                                 yaw_span=np.pi / 2 * 0.9)

    def worldbody_xml(self) -> str:
        return f'''<body name="object">
      <freejoint name="object"/>
      <geom name="coin" type="cylinder" size="{COIN_RADIUS} {COIN_HALF_THICKNESS}" mass="{COIN_MASS}"
            rgba="0.8 0.65 0.3 1"/>
    </body>'''

