"""The robosuite family: robosuite's own Panda scenes (robot, BASIC controller with the arm's OSC_POSE on
absolute pose targets at 20 Hz, success predicate) under this project's protocol and noise.

A task is one file here (a `tasks.robosuite.task.RobosuiteTask` subclass and its scripted expert) plus one
line in `TASKS` below. Scored by success; evaluated on 16 fixed initial conditions x 3 trials whose seeds
come from (task, initial condition, trial, eval seed). `suite` imports robosuite quietly and checks its
version, the env and robot names and the controller; `env` is the gymnasium wrapper.
"""

from tasks.family import Family
from tasks.robosuite.lift import Lift
from tasks.robosuite.nut_assembly_square import NutAssemblySquare

TASKS = {
    "Lift": Lift,
    "NutAssemblySquare": NutAssemblySquare,
}

FAMILY = Family(name="robosuite", tasks=TASKS, doc=__doc__.splitlines()[0],
                entry_point="tasks.robosuite.env:RobosuiteEnv")
