"""Study runner, evaluation protocol, statistics, MLflow tracking and the command line."""
