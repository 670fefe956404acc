"""The chopstick family: MuJoCo scenes with a chopstick end effector tracking a 6-DoF pose target at 20 Hz.

A task is one file here (a `tasks.chopsticks.task.Task` subclass and its scripted expert) plus one line in
`TASKS` below. Scored by success; evaluated on 16 fixed initial conditions x 3 trials whose seeds come from
(task, initial condition, trial, eval seed).
"""

from tasks.chopsticks.gear_insertion import GearInsertion
from tasks.chopsticks.grasp_coin import GraspCoin
from tasks.chopsticks.grasp_cube import GraspCube
from tasks.family import Family

TASKS = {
    "GraspCube": GraspCube,
    "GraspCoin": GraspCoin,
    "GearInsertion": GearInsertion,
}

FAMILY = Family(name="chopsticks", tasks=TASKS, doc=__doc__.splitlines()[0],
                entry_point="tasks.chopsticks.env:ChopstickEnv")
