#include "lidarnn/sensors/calibration.hpp"
