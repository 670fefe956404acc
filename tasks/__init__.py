"""Simulated fine-manipulation tasks (MuJoCo, chopstick end effector), scripted experts and datasets.

Importing the package registers every task with gymnasium as `ccil_bench/<Name>-v<version>`.
"""

from tasks.registry import register_gymnasium_envs

register_gymnasium_envs()
