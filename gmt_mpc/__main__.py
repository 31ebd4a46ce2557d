"""``python -m gmt_mpc``: the ``gmt-mpc`` command."""

from .cli import main

raise SystemExit(main())
