"""Figures and PDF reports, drawn from the MLflow record alone."""
