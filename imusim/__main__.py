import sys

from imusim.cli import main

sys.exit(main())
