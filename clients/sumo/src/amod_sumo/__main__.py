import sys

from amod_sumo.cli import main

sys.exit(main())
