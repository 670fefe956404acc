"""Simulated fine-manipulation tasks (MuJoCo, chopstick end effector), scripted experts and datasets.

Importing the package registers every task with gymnasium as `ccil_bench/<Name>-v<version>`.
"""

import os

# Offscreen rendering on a CPU: MuJoCo picks its OpenGL backend when it is first imported, so the
# headless default (Debian's libosmesa6) is set before that; a user's own MUJOCO_GL wins.
os.environ.setdefault("MUJOCO_GL", "osmesa")

from tasks.registry import register_gymnasium_envs  # noqa: E402

register_gymnasium_envs()
