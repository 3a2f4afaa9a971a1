"""pamarm: pneumatic artificial-muscle arm with an MR brake (Tomori, Midorikawa, Nakamura 2013)."""

__version__ = "0.1.0"
