"""Imitation-learning methods: BC, NoiseBC and CCIL, and what they share."""
