"""python -m vfbubbles: the command line."""

from vfbubbles.cli import main

raise SystemExit(main())
