import sys

from citywalker.cli import main

sys.exit(main())
