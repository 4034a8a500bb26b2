"""``python -m lanegraph`` is the same as the ``lanegraph`` command."""

from lanegraph.cli import main

raise SystemExit(main())
