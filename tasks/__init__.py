"""Tasks (one folder per family, `tasks.registry`), the generic rollout loop, datasets and layouts.

Importing the package imports no family: `tasks.registry` loads them on first use and registers their
tasks with gymnasium.
"""

import os

# Offscreen rendering on a CPU: MuJoCo picks its OpenGL backend when it is first imported, so the
# headless default (Debian's libosmesa6) is set before that; a user's own MUJOCO_GL wins.
os.environ.setdefault("MUJOCO_GL", "osmesa")
