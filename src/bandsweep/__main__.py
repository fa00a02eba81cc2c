"""``python -m bandsweep``: the same command as ``bandsweep``."""

from bandsweep.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
