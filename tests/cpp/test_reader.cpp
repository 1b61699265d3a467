// The reader's summary of what it could not decode (reader/reader.hpp, UnknownTraffic): what a
// run that decodes nothing reports, bounded whatever arrives.
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "lidarnn/reader/reader.hpp"
#include "lidarnn/source/queue_source.hpp"

using namespace lidarnn;

namespace {

// A reader over datagrams of `sizes[i]` bytes (all 0x5a: no sensor's header) to `ports[i]`.
Reader reader_of(const std::vector<uint16_t>& ports, const std::vector<size_t>& sizes,
                 ReaderOptions opt = {}) {
  auto pulled = std::make_shared<size_t>(0);
  auto src = make_fed_source(
      [=](FedPacket& out) {
        if (*pulled == ports.size()) return false;
        out.payload.assign(sizes[*pulled], 0x5a);
        out.dst_port = ports[*pulled];
        ++*pulled;
        return true;
      },
      "crafted");
  return Reader(std::move(src), std::move(opt));
}

}  // namespace

TEST(Reader, CountsWhatItCouldNotDecodeByPortAndSize) {
  Reader r = reader_of({6699, 6699, 53, 2368}, {100, 1248, 40, 1206});
  EXPECT_FALSE(r.next());
  const UnknownTraffic& t = r.unknown_traffic();
  EXPECT_EQ(t.packets, 4);
  EXPECT_EQ(t.bytes_min, 40u);
  EXPECT_EQ(t.bytes_max, 1248u);
  EXPECT_EQ(t.ports, (std::map<int, int64_t>{{53, 1}, {2368, 1}, {6699, 2}}));
  EXPECT_EQ(r.stats().at("foreign"), 4);
}

TEST(Reader, UnknownPortsAreBoundedTheRestCountedTogether) {
  std::vector<uint16_t> ports;
  std::vector<size_t> sizes;
  for (uint16_t p = 1000; p < 1100; ++p) {  // 100 ports, 2 datagrams each
    ports.insert(ports.end(), {p, p});
    sizes.insert(sizes.end(), {64, 64});
  }
  ReaderOptions opt;
  opt.decoder.data_port = 999;  // nothing listened to arrives
  Reader r = reader_of(ports, sizes, opt);
  EXPECT_FALSE(r.next());
  const UnknownTraffic& t = r.unknown_traffic();
  EXPECT_EQ(t.packets, 200);
  ASSERT_EQ(t.ports.size(), UnknownTraffic::kMaxPortsSeen + 1);
  EXPECT_EQ(t.ports.at(1000), 2);
  EXPECT_EQ(t.ports.at(-1), 200 - 2 * static_cast<int64_t>(UnknownTraffic::kMaxPortsSeen));
}
