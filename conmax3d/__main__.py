import sys

from conmax3d.cli import main

sys.exit(main())
