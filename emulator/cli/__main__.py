"""``python -m emulator.cli``: what `tsitl up` starts its children with."""

import sys

from emulator.cli import main

sys.exit(main())
