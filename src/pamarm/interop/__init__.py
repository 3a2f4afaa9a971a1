"""pamarm in other tools: :mod:`pamarm.interop.control` (python-control systems of the plant)."""
