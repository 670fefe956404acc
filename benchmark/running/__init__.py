"""An invocation of a study run: the plan's job graph through an executor (invocation), every event of the run
written to the record from one place (journal), SIGTERM and SIGHUP handled as Ctrl-C is (signals)."""
