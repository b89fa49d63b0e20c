import sys

from emulator.testbed.cli import main

sys.exit(main())
