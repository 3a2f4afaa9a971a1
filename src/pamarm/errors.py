"""The errors pamarm raises on purpose (the bottom layer: every other module may import it)."""


class PamarmError(Exception):
    """Base of every error pamarm raises on purpose."""


class ParameterError(PamarmError, ValueError):
    """A parameter is missing, unknown, of the wrong type, non-finite or out of its bounds."""


def error_line(exc: BaseException) -> str:
    """The one line (no newline) the CLI prints on stderr for an error pamarm raised on purpose: bad
    input, an unknown key, an infeasible task. ``pamarm explore`` shows the same line in the page."""
    return f"pamarm: error: {exc}"


def failure_line(exc: BaseException) -> str:
    """The one line for a simulation that stopped on a non-finite state or a violated bound."""
    return f"pamarm: simulation failed: {exc}"
