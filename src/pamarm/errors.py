"""The errors pamarm raises on purpose (the bottom layer: every other module may import it)."""


class PamarmError(Exception):
    """Base of every error pamarm raises on purpose."""


class ParameterError(PamarmError, ValueError):
    """A parameter is missing, unknown, of the wrong type, non-finite or out of its bounds."""
