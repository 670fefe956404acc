"""Where and in what order jobs run: executors (local pool, serial, Ray), the scheduler, files shipped by
value to workers, free disk space. Imports nothing else of benchmark (the rooms' order: ARCHITECTURE.md)."""
