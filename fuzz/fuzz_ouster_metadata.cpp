// The Ouster metadata JSON (nlohmann/json underneath: its exceptions must surface as
// lidarnn::Error): any text read, and a metadata that parses must describe a sensor whose
// packets and geometry can be made (sizes consistent, the shift table inside the grid).
#include <cstdint>
#include <cstdlib>
#include <string>

#include "lidarnn/error.hpp"
#include "lidarnn/sensors/ouster/metadata.hpp"
#include "lidarnn/sensors/ouster/ouster.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  (void)lidarnn::ouster::looks_like_metadata(text);
  try {
    const lidarnn::ouster::Metadata m = lidarnn::ouster::parse_metadata(text, "fuzz.json");
    if (m.beams() < 1 || m.beams() > 128 || m.columns_per_packet > m.columns_per_frame ||
        m.packet_bytes() <= 0 || m.pixel_shift_by_row.size() != size_t(m.beams()) ||
        m.beam_azimuth_deg.size() != size_t(m.beams()))
      std::abort();  // accepted, but not a sensor the decoder can serve: a finding
    lidarnn::Calibration cal;
    cal.vertical_deg = m.beam_altitude_deg;
    if (size_t(m.beams()) * m.columns_per_frame <= 65536) {
      const lidarnn::ouster::Geometry g(m, cal);
      for (int b = 0; b < m.beams(); ++b)
        for (int mid = 0; mid < m.columns_per_frame; mid += 97)
          if (g.cell(b, mid) >= size_t(m.beams()) * m.columns_per_frame) std::abort();
    }
  } catch (const lidarnn::Error&) {
  }
  return 0;
}
