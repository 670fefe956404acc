"""Statistics of success counts and returns, and the power of the tests (pure functions of numbers; the
reports use them too). Imports only benchmark.names of benchmark."""
