import sys

from ucfas_mav.cli import main

sys.exit(main())
