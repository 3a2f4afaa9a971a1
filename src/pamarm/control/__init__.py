"""Controllers: the pressure feed-forward and the brake laws. Importing the package registers the
built-in brake laws (:mod:`pamarm.control.laws`) in :mod:`pamarm.control.registry`."""

from pamarm.control import laws as _laws  # noqa: F401 (registers the built-in laws)
