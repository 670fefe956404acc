"""What an invocation of a study will do, before it does it: the shared work and cells left (plan), the jobs as
typed nodes of a dependency graph (jobs: each kind owns how it is built, what its outcome does and what it
costs), where shared products and a cell's artifacts lie (work). Reads the record, writes nothing."""
