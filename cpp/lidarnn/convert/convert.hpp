// The per-point conversion kernels (paper §II-A): table look-ups, multiplies and adds on the raw
// distance. Inputs are structure-of-arrays so a batch is one tight loop.
//   raw[i]      raw distance (sensor units; 0 = no return)
//   chan[i]     laser channel
//   az_cdeg[i]  encoder azimuth of the slot, 0.01 deg, 0..35999 (before horizontal offsets)
#pragma once

#include <cstddef>
#include <cstdint>

#include "lidarnn/convert/tables.hpp"
#include "lidarnn/sensors/calibration.hpp"

namespace lidarnn {

/// Float path: xyz_m[3 i + k], metres, sensor frame.
void convert_float(const ConversionTables& t, const uint16_t* raw, const uint8_t* chan,
                   const uint16_t* az_cdeg, size_t n, float* xyz_m);

/// Fixed-point path (the integer model): xyz_mm[3 i + k], millimetres, sensor frame.
void convert_fixed(const ConversionTables& t, const uint16_t* raw, const uint8_t* chan,
                   const uint16_t* az_cdeg, size_t n, int32_t* xyz_mm);

/// Float64 reference straight from the calibration (no tables), for tests and error reports.
void convert_reference(const Calibration& cal, uint16_t raw, int chan, int az_cdeg,
                       double xyz_m[3]);

}  // namespace lidarnn
