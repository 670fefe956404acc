"""Simulated fine-manipulation tasks (MuJoCo, chopstick end effector), scripted experts and datasets."""
