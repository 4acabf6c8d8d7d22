"""``python -m flexsat``: the command-line interface."""

from flexsat.cli import main

raise SystemExit(main())
