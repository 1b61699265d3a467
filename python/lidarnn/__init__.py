"""lidarnn: nearest-neighbour search for 3-D LiDAR scan matching.

Sensor front ends (RoboSense RS-16 and RS-Helios, Velodyne VLP-16, HDL-32E, VLP-32C; pcap, ROS 2
bags, raw payloads, live UDP), organized frames, the paper's fixed-point conversion, a simulator
of real RS-16 packets, NN engines over base frames, ICP and odometry (``lidarnn.Odometry``), and
the integer model of the RTL twin (``lidarnn.hw``).
"""

from . import _core
from ._core import Error
from .frame import Frame
from .io import Stream, info, open, sensors  # noqa: A004 - lidarnn.open is the public name
from .nn import NearestNeighbors, NNResult
from .odometry import Odometry
from .organize import organize

__version__ = _core.__version__

__all__ = [
    "Error",
    "Frame",
    "NNResult",
    "NearestNeighbors",
    "Odometry",
    "Stream",
    "info",
    "open",
    "organize",
    "sensors",
    "__version__",
]
