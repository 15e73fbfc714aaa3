"""`python -m hiroc ...` (and `torchrun -m hiroc ...`) run the CLI."""

from hiroc.cli import main

raise SystemExit(main())
