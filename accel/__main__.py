import sys

from accel.build import main

sys.exit(main())
