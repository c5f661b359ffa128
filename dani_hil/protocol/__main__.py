"""`python -m dani_hil.protocol decode|encode`: the stream CLI (lives in dani_hil.cli.protocol)."""

from dani_hil.cli.protocol import main

raise SystemExit(main())
