"""The shared scene: a table and a chopstick end effector on a base that tracks a 6-DoF pose target.

The base is a floating body on six actuated joints (x, y, z slides, then x, y, z hinges about the tool
centre point, so R = Rx(a) Ry(b) Rz(c)), each driven by a position servo with gravity compensation,
as a stiff industrial arm with a 1 kHz joint controller would track an end-effector pose. The servo set
points pass through a first-order filter (time constant SETPOINT_TAU) so that a new 20 Hz target is
approached smoothly instead of as a step; this is what keeps the stiff contacts stable when the base
rotates. Two capsule sticks hang from hinges at the top of the hand; both hinges follow the one commanded
opening (one degree of freedom), and the sticks may cross a little so that a position command below the
object's width squeezes it.

Frames: the end-effector frame's origin is the tool centre point (TCP): between the two stick tips, at
the height of the bottom of the tips. With identity orientation the sticks point down (-z) and close
along the frame's y axis. The table top is the plane z = 0.

Contact settings (measured, see DESIGN.md): default solref 0.02 lets the sticks sink into a 1 cm cube,
so every geom uses solref "0.004 1", solimp "0.95 0.99 0.001", condim 4, with an elliptic cone,
impratio 10 and 100 solver iterations at a 1 ms step.
"""

from __future__ import annotations

import numpy as np

TIMESTEP = 0.001  # s (1 kHz physics)
CONTROL_HZ = 20
PHYSICS_STEPS_PER_ACTION = round(1.0 / (CONTROL_HZ * TIMESTEP))  # 50

STICK_RADIUS = 0.0025  # m
STICK_LENGTH = 0.12  # m, hinge to the bottom of the tip
TIP_ARM = STICK_LENGTH - STICK_RADIUS  # hinge to the centre of the tip's end sphere
SETPOINT_TAU = 0.015  # s, set-point filter of every servo

# Workspace: bounds of the target (and of the action space).
POS_LOW = np.array([-0.15, -0.15, -0.005])
POS_HIGH = np.array([0.15, 0.15, 0.20])
OPENING_LOW, OPENING_HIGH = -0.01, 0.06  # m, tip gap; negative = commanded past contact (a squeeze)
# Reachable base orientation (intrinsic x-y-z Euler angles, rad); targets beyond are clipped.
EULER_LOW = np.array([-0.6, -0.6, -np.pi / 2])
EULER_HIGH = np.array([0.6, 0.6, np.pi / 2])

HOME_POS = np.array([0.0, 0.0, 0.08])
HOME_OPENING = 0.02

EE_JOINTS = ("ee_x", "ee_y", "ee_z", "ee_rx", "ee_ry", "ee_rz")
STICK_JOINTS = ("stick_l", "stick_r")
STICK_GEOMS = ("stick_l", "stick_r")

# Servo gains per joint group: (kp, kv, force limit, armature)
_SLIDE = (2000.0, 40.0, 30.0, 0.1)  # N/m, N s/m, N, kg
_HINGE = (20.0, 0.4, 3.0, 0.002)  # N m/rad, N m s/rad, N m, kg m^2
_STICK = (3.0, 0.036, 0.5, 1e-4)


def opening_to_angle(opening: float | np.ndarray) -> float | np.ndarray:
    """Stick hinge angle that puts the tip surfaces `opening` metres apart."""
    return np.arcsin(np.clip(np.asarray(opening) / (2 * TIP_ARM), -1.0, 1.0))


def _joint(name: str, kind: str, axis: str, gains: tuple[float, float, float, float], extra: str = "") -> str:
    return f'<joint name="{name}" type="{kind}" axis="{axis}" armature="{gains[3]}" {extra}/>'


def _servo(joint: str, gains: tuple[float, float, float, float], ctrlrange: tuple[float, float]) -> str:
    kp, kv, force, _ = gains
    return (f'<general name="{joint}" joint="{joint}" dyntype="filterexact" dynprm="{SETPOINT_TAU}" '
            f'gainprm="{kp}" biastype="affine" biasprm="0 {-kp} {-kv}" '
            f'ctrlrange="{ctrlrange[0]:.6g} {ctrlrange[1]:.6g}" forcerange="{-force} {force}"/>')


def _look_at(pos: tuple[float, float, float], target: tuple[float, float, float]) -> str:
    """MJCF camera attributes: at `pos`, looking at `target`, the image's up towards +z."""
    back = np.subtract(pos, target)
    back /= np.linalg.norm(back)
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    return f'pos="{pos[0]} {pos[1]} {pos[2]}" xyaxes="{" ".join(f"{v:.4f}" for v in (*right, *up))}"'


def scene_xml(name: str, worldbody: str, assets: str = "", contact: str = "") -> str:
    """The full MJCF of a task: the shared scene plus the task's bodies (`worldbody`), assets and
    contact pairs/excludes."""
    r, length = STICK_RADIUS, STICK_LENGTH
    theta_low, theta_high = opening_to_angle(OPENING_LOW), opening_to_angle(OPENING_HIGH)
    slides = "\n".join(_joint(f"ee_{a}", "slide", ax, _SLIDE)
                       for a, ax in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1")))
    hinges = "\n".join(_joint(f"ee_r{a}", "hinge", ax, _HINGE)
                       for a, ax in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1")))
    stick_range = f'range="{theta_low - 0.05:.4f} {theta_high + 0.05:.4f}"'
    sticks = "\n".join(
        f'''<body name="{s}" pos="0 {sign * r} {length}" gravcomp="1">
          {_joint(s, "hinge", f"{sign} 0 0", _STICK, stick_range)}
          <geom name="{s}" type="capsule" fromto="0 0 0 0 0 {-TIP_ARM}" size="{r}" density="1000"
                rgba="0.85 0.7 0.45 1"/>
        </body>''' for s, sign in (("stick_l", 1), ("stick_r", -1)))
    servos = "\n".join(
        [_servo(j, _SLIDE, (POS_LOW[i], POS_HIGH[i])) for i, j in enumerate(EE_JOINTS[:3])]
        + [_servo(j, _HINGE, (EULER_LOW[i], EULER_HIGH[i])) for i, j in enumerate(EE_JOINTS[3:])]
        + [_servo(j, _STICK, (theta_low, theta_high)) for j in STICK_JOINTS])
    return f'''<mujoco model="ccil_bench_{name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" cone="elliptic" impratio="10" iterations="100"/>
  <visual><global offwidth="640" offheight="480"/><quality shadowsize="1024"/></visual>
  <default>
    <geom condim="4" friction="1 0.005 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"/>
  </default>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1=".75 .8 .9" rgb2=".3 .35 .4" width="64" height="64"/>
    <texture name="grid" type="2d" builtin="checker" rgb1=".55 .5 .45" rgb2=".5 .45 .4" width="64" height="64"/>
    <material name="table" texture="grid" texrepeat="12 12"/>
    {assets}
  </asset>
  <worldbody>
    <light pos="0.1 -0.2 0.6" dir="-0.1 0.2 -0.6" directional="true"/>
    <camera name="front" {_look_at((0.16, -0.16, 0.12), (0.0, 0.0, 0.035))}/>
    <camera name="top" pos="0 0 0.45" xyaxes="1 0 0 0 1 0"/>
    <geom name="table" type="box" pos="0 0 -0.02" size="0.3 0.3 0.02" material="table"/>
    <body name="ee" gravcomp="1">
      {slides}
      {hinges}
      <site name="tcp" size="0.001" rgba="1 0 0 1"/>
      <geom name="hand" type="box" pos="0 0 {length + 0.012}" size="0.012 0.02 0.012" mass="0.1"
            contype="0" conaffinity="0" rgba="0.3 0.3 0.35 1"/>
      {sticks}
    </body>
    {worldbody}
  </worldbody>
  <contact>
    <exclude body1="stick_l" body2="stick_r"/>
    {contact}
  </contact>
  <actuator>
    {servos}
  </actuator>
</mujoco>'''
