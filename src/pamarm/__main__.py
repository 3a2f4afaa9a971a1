"""``python -m pamarm``: the command line."""

from pamarm.cli import entry

raise SystemExit(entry())
