"""The old name of :mod:`lidarnn.bench.nn`, kept for one release: the same module object."""

import sys

from .bench import nn as _nn

sys.modules[__name__] = _nn
