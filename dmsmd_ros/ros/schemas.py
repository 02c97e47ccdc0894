"""``python -m dmsmd_ros.ros.schemas`` (msg_schemas/README.md): the module is :mod:`.recording.schemas`."""

import sys

from .recording.schemas import *  # noqa: F403
from .recording.schemas import main

if __name__ == "__main__":
    sys.exit(main())
