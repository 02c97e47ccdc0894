"""``python -m dmsmd_ros.ros.landmarks DIR``: the player and every robot's node in one process (:mod:`.driver`)."""

import sys

from ..conventions import stop

if __name__ == "__main__":
    from .driver import main

    sys.exit(stop.run(main))
