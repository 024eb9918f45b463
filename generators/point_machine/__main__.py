"""``python -m generators.point_machine``: the signature report of the point-machine datasets (``lab.report``)."""

import sys

from generators.point_machine.lab.report import main

if __name__ == "__main__":
    sys.exit(main())
