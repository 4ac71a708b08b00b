"""``python -m emulator.cli``: what `tsitl up` starts its children with."""

import sys

from emulator.cli import main

if __name__ == "__main__":  # not again in a spawned process, which imports this module
    sys.exit(main())
