"""The pick-and-place task: a state machine run from its transition table, the sorting plan,
feasibility checks, safety guards and the run report."""
