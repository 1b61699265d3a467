"""lidarnn: nearest-neighbour search for 3-D LiDAR scan matching.

Sensor front ends (RoboSense RS-16, ...), organized frames, fixed-point conversion, a simulator,
and (in later releases) NN engines, ICP and the RTL twin of the paper's FPGA design.
"""

from importlib.metadata import PackageNotFoundError, version as _pkg_version

from . import _core
from .frame import Frame

__version__ = _core.__version__

__all__ = ["Frame", "__version__"]
