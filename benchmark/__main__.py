import sys

from benchmark.cli import main

# Guarded: the runner's worker processes are spawned and import the main module again.
if __name__ == "__main__":
    sys.exit(main())
