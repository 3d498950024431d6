import sys

from act_phys.cli import main

sys.exit(main())
