"""``python -m missions.sweep SPEC.toml``: the same as ``dscquad sweep``."""

import sys

from missions.sweep.cli import main

if __name__ == "__main__":
    sys.exit(main())
