// The cells of an organized grid worth a look: valid, finite and (optionally) within a range
// gate. Every pass over a frame (the query subsample, a base's thinning, its world points) starts
// with them, and over a real scan's holes a branch per cell mispredicted most of the time.
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>

namespace lidarnn::nn {

/// The indices, in cell order, of the cells whose three float coordinates (xyz: 3 per cell) are
/// finite, whose valid byte is set (valid null: every cell) and whose squared range, in double,
/// lies in [min_r2, max_r2]; written to out, their number returned. out must have room for
/// cells + kUsableSlack entries (whole vectors are stored).
inline constexpr size_t kUsableSlack = 8;
size_t usable_cells(const float* xyz, const uint8_t* valid, size_t cells, uint32_t* out,
                    double min_r2 = -std::numeric_limits<double>::infinity(),
                    double max_r2 = std::numeric_limits<double>::infinity());
/// first + i for each i < m whose mark[i] is nonzero, in order, written to out (room for
/// m + kUsableSlack entries); their number returned.
size_t marked_indices(const uint8_t* mark, size_t m, uint32_t first, uint32_t* out);

}  // namespace lidarnn::nn
