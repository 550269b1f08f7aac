"""``python -m wallfollow``: the command line."""

from wallfollow.cli import main

raise SystemExit(main())
