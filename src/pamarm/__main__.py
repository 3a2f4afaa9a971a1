"""``python -m pamarm``: the command line."""

from pamarm.cli import main

raise SystemExit(main())
