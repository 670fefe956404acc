"""A study: its file expanded into cells (design), declared claims (analysis), one cell trained and
evaluated on the protocol (cell, protocol, progress, policy_factory), its cost and power before it runs
(estimate, plan)."""
