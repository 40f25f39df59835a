"""``python -m relvis_warp.bench``: the ``relvis bench`` command on its own."""

import sys

from . import main

sys.exit(main())
