"""The planning stages' one error."""


class PlanningError(RuntimeError):
    """The planner could not produce a safe plan; the message says what failed where."""
