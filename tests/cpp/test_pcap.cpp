// open_pcap / PcapWriter on files written here (frames built by hand in link_util.hpp).
#include <gtest/gtest.h>
#include <pcap/pcap.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/source/source.hpp"
#include "link_util.hpp"

namespace lidarnn {
namespace {

using namespace lidarnn_test;

// ---- files ----

std::string temp_path(const std::string& name) {
  return ::testing::TempDir() + "lidarnn_pcap_" + name;
}

// Raw frames through libpcap's dump API (microsecond pcap) with any link type; a non-zero
// wire_bytes above the frame size makes a snaplen-cut record.
struct RawFrame {
  Bytes bytes;
  uint32_t wire_bytes = 0;  // 0: bytes.size()
  int64_t stamp_us = 0;
};
void write_frames(const std::string& path, int dlt, const std::vector<RawFrame>& frames) {
  pcap_t* pcap = pcap_open_dead(dlt, 65535);
  ASSERT_NE(pcap, nullptr);
  pcap_dumper_t* dumper = pcap_dump_open(pcap, path.c_str());
  ASSERT_NE(dumper, nullptr) << pcap_geterr(pcap);
  for (const RawFrame& f : frames) {
    pcap_pkthdr h{};
    h.ts.tv_sec = static_cast<time_t>(f.stamp_us / 1'000'000);
    h.ts.tv_usec = static_cast<suseconds_t>(f.stamp_us % 1'000'000);
    h.caplen = static_cast<bpf_u_int32>(f.bytes.size());
    h.len = f.wire_bytes != 0 ? f.wire_bytes : h.caplen;
    pcap_dump(reinterpret_cast<u_char*>(dumper), &h, f.bytes.data());
  }
  pcap_dump_close(dumper);
  pcap_close(pcap);
}

std::vector<Packet> read_all(PacketSource& src, std::vector<Bytes>* payloads = nullptr) {
  std::vector<Packet> packets;
  Packet p;
  while (src.next(p)) {
    if (payloads != nullptr) payloads->emplace_back(p.data, p.data + p.size);
    packets.push_back(p);
  }
  return packets;
}

std::string error_of(const std::string& path) {
  try {
    open_pcap(path);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(Pcap, RoundTrip) {
  const std::string path = temp_path("roundtrip.pcap");
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> byte(0, 255), size(0, 1400);
  std::uniform_int_distribution<uint32_t> any32;
  std::vector<PcapRecord> written;
  int64_t stamp_ns = 1'700'000'000'123'456'789;
  {
    PcapWriter w(path);
    for (int i = 0; i < 50; ++i) {
      PcapRecord r;
      r.stamp_ns = stamp_ns;
      stamp_ns += 1'000'000 + any32(rng) % 1000;  // ~1 ms apart, odd nanoseconds
      r.src_ip = any32(rng);
      r.dst_ip = any32(rng);
      r.src_port = static_cast<uint16_t>(any32(rng));
      r.dst_port = static_cast<uint16_t>(any32(rng));
      r.payload.resize(static_cast<size_t>(size(rng)));
      for (uint8_t& b : r.payload) b = static_cast<uint8_t>(byte(rng));
      w.write(r);
      written.push_back(r);
    }
    EXPECT_EQ(w.records(), 50);
    w.close();
    w.close();  // idempotent
  }
  auto src = open_pcap(path);
  std::vector<Bytes> payloads;
  const auto packets = read_all(*src, &payloads);
  ASSERT_EQ(packets.size(), written.size());
  for (size_t i = 0; i < packets.size(); ++i) {
    SCOPED_TRACE(i);
    EXPECT_EQ(packets[i].capture_ns, written[i].stamp_ns);
    EXPECT_EQ(packets[i].src_ip, written[i].src_ip);
    EXPECT_EQ(packets[i].src_port, written[i].src_port);
    EXPECT_EQ(packets[i].dst_port, written[i].dst_port);
    EXPECT_EQ(packets[i].position, static_cast<int64_t>(i) + 1);
    EXPECT_EQ(payloads[i], written[i].payload);
  }
  EXPECT_EQ(src->stats().records, 50);
  EXPECT_EQ(src->stats().udp_packets, 50);
  EXPECT_EQ(src->stats().malformed + src->stats().non_udp + src->stats().fragments, 0);
  EXPECT_FALSE(src->stats().truncated_file);
  EXPECT_EQ(src->describe(), "pcap '" + path + "' (link type EN10MB)");
  Packet again;
  EXPECT_FALSE(src->next(again));
}

TEST(Pcap, WriterHeaders) {
  const std::string path = temp_path("headers.pcap");
  {
    PcapWriter w(path);
    PcapRecord r;
    r.stamp_ns = 5;
    r.payload = payload_of(30);
    w.write(r);
    w.write(r);
  }  // destructor closes
  char errbuf[PCAP_ERRBUF_SIZE];
  pcap_t* pcap = pcap_open_offline(path.c_str(), errbuf);
  ASSERT_NE(pcap, nullptr) << errbuf;
  EXPECT_EQ(pcap_datalink(pcap), DLT_EN10MB);
  pcap_pkthdr* h = nullptr;
  const u_char* d = nullptr;
  for (uint16_t id = 0; id < 2; ++id) {
    ASSERT_EQ(pcap_next_ex(pcap, &h, &d), 1);
    ASSERT_EQ(h->caplen, 14u + 20 + 8 + 30);
    EXPECT_EQ(Bytes(d, d + 6), Bytes(6, 0xff));
    EXPECT_EQ(Bytes(d + 6, d + 12), (Bytes{0x00, 0x1c, 0x23, 0x17, 0x4a, 0xcc}));
    const u_char* ip = d + 14;
    EXPECT_EQ(ip[0], 0x45);
    EXPECT_EQ((ip[4] << 8) | ip[5], id);
    EXPECT_EQ((ip[6] << 8) | ip[7], 0x4000);  // DF
    EXPECT_EQ(ip[8], 64);
    EXPECT_EQ(ip[9], 17);
    uint32_t sum = 0;
    for (int i = 0; i < 20; i += 2) sum += static_cast<uint32_t>((ip[i] << 8) | ip[i + 1]);
    while (sum >> 16) sum = (sum & 0xFFFF) + (sum >> 16);
    EXPECT_EQ(sum, 0xFFFFu) << "IPv4 header checksum";
    EXPECT_EQ((ip[20 + 6] << 8) | ip[20 + 7], 0);  // UDP checksum not computed
  }
  pcap_close(pcap);
}

TEST(Pcap, WriterRejectsBadRecords) {
  const std::string path = temp_path("reject.pcap");
  PcapWriter w(path);
  PcapRecord big;
  big.payload.resize(65535 - 42 + 1);
  EXPECT_THROW(w.write(big), Error);
  PcapRecord negative;
  negative.stamp_ns = -1;
  EXPECT_THROW(w.write(negative), Error);
  w.close();
  EXPECT_THROW(w.write(PcapRecord{}), Error);
  EXPECT_EQ(w.records(), 0);
  EXPECT_THROW(PcapWriter(temp_path("no_such_dir/x.pcap")), Error);
}

TEST(Pcap, TruncatedFile) {
  const std::string path = temp_path("cut.pcap");
  {
    PcapWriter w(path);
    for (int i = 0; i < 10; ++i) {
      PcapRecord r;
      r.stamp_ns = 1'000'000'000LL * i;
      r.payload = payload_of(100, static_cast<uint8_t>(i));
      w.write(r);
    }
  }
  std::filesystem::resize_file(path, std::filesystem::file_size(path) - 50);
  auto src = open_pcap(path);
  std::vector<Bytes> payloads;
  const auto packets = read_all(*src, &payloads);
  ASSERT_EQ(packets.size(), 9u);
  EXPECT_EQ(payloads[8], payload_of(100, 8));
  EXPECT_EQ(src->stats().records, 9);
  EXPECT_TRUE(src->stats().truncated_file);
  EXPECT_NE(src->stats().truncation.find(path + ": capture ends inside record 10 ("),
            std::string::npos)
      << src->stats().truncation;
  Packet p;
  EXPECT_FALSE(src->next(p));

  // Cut inside the 16-byte header of record 10 (file header 24, records 16 + 142 bytes each).
  std::filesystem::resize_file(path, 24 + 9 * (16 + 142) + 7);
  auto src2 = open_pcap(path);
  EXPECT_EQ(read_all(*src2).size(), 9u);
  EXPECT_TRUE(src2->stats().truncated_file);
}

TEST(Pcap, TruncatedRecords) {
  const std::string path = temp_path("snaplen.pcap");
  const Bytes full = ethernet(ipv4_udp(payload_of(100)));
  const Bytes padded = cat(ethernet(ipv4_udp(payload_of(2))), Bytes(16, 0));
  write_frames(
      path, DLT_EN10MB,
      {{Bytes(full.begin(), full.begin() + 60), static_cast<uint32_t>(full.size()), 1},
       // Only Ethernet padding is missing: the datagram is whole and is delivered.
       {Bytes(padded.begin(), padded.end() - 10), static_cast<uint32_t>(padded.size()), 2}});
  auto src = open_pcap(path);
  std::vector<Bytes> payloads;
  const auto packets = read_all(*src, &payloads);
  ASSERT_EQ(packets.size(), 1u);
  EXPECT_EQ(payloads[0], payload_of(2));
  EXPECT_EQ(packets[0].position, 2);
  EXPECT_EQ(packets[0].capture_ns, 2000);  // microsecond file -> ns
  EXPECT_EQ(src->stats().records, 2);
  EXPECT_EQ(src->stats().truncated_records, 2);
  EXPECT_EQ(src->stats().malformed, 0);
  EXPECT_FALSE(src->stats().truncated_file);
}

TEST(Pcap, CountsSkippedRecords) {
  const std::string path = temp_path("mixed.pcap");
  Ipv4Spec tcp, frag, bad_udp;
  tcp.protocol = 6;
  frag.flags_offset = 0x2000;
  bad_udp.udp_bytes = 4;
  write_frames(path, DLT_EN10MB,
               {{ethernet(ipv4_udp(payload_of(10), tcp))},
                {ethernet(Bytes(28, 0), 0x0806)},
                {ethernet(ipv4_udp(payload_of(10), frag))},
                {ethernet(ipv4_udp(payload_of(10), bad_udp))},
                {ethernet(ipv4_udp(payload_of(10)), 0x0800, {0x8100})}});
  auto src = open_pcap(path);
  const auto packets = read_all(*src);
  ASSERT_EQ(packets.size(), 1u);
  EXPECT_EQ(packets[0].position, 5);
  const SourceStats& s = src->stats();
  EXPECT_EQ(s.records, 5);
  EXPECT_EQ(s.non_udp, 2);
  EXPECT_EQ(s.fragments, 1);
  EXPECT_EQ(s.malformed, 1);
  EXPECT_EQ(s.udp_packets, 1);
}

TEST(Pcap, OtherLinkTypes) {
  const Bytes p = payload_of(25);
  const std::vector<std::pair<int, Bytes>> cases = {
      {DLT_LINUX_SLL, sll(ipv4_udp(p))},
      {DLT_LINUX_SLL2, sll2(ipv4_udp(p))},
      {DLT_RAW, ipv4_udp(p)},
      {DLT_IPV4, ipv4_udp(p)},
      {DLT_NULL, cat(Bytes{2, 0, 0, 0}, ipv4_udp(p))},
      {DLT_LOOP, cat(Bytes{0, 0, 0, 2}, ipv4_udp(p))},
  };
  for (const auto& [dlt, frame] : cases) {
    SCOPED_TRACE(dlt);
    const std::string path = temp_path("dlt" + std::to_string(dlt) + ".pcap");
    write_frames(path, dlt, {{frame}});
    auto src = open_pcap(path);
    std::vector<Bytes> payloads;
    ASSERT_EQ(read_all(*src, &payloads).size(), 1u);
    EXPECT_EQ(payloads[0], p);
    EXPECT_NE(src->describe().find(pcap_datalink_val_to_name(dlt)), std::string::npos)
        << src->describe();
  }
}

TEST(Pcap, MissingFileThrows) {
  const std::string path = temp_path("does_not_exist.pcap");
  const std::string msg = error_of(path);
  EXPECT_NE(msg.find("cannot open capture '" + path + "'"), std::string::npos) << msg;
}

TEST(Pcap, NotACaptureThrows) {
  const std::string path = temp_path("not_a_capture.pcap");
  std::ofstream(path) << "this is a text file, not a capture, but long enough to have a magic\n";
  const std::string msg = error_of(path);
  EXPECT_NE(msg.find(path), std::string::npos) << msg;
  EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
}

TEST(Pcap, UnsupportedLinkTypeThrows) {
  const std::string path = temp_path("user0.pcap");
  write_frames(path, DLT_USER0, {{payload_of(20)}});
  const std::string msg = error_of(path);
  EXPECT_NE(msg.find(path + ": unsupported link type 147 (USER0); supported:"), std::string::npos)
      << msg;
}

TEST(Pcap, NegativeLayerBytesThrow) {
  const std::string path = temp_path("layers_neg.pcap");
  PcapWriter(path).close();
  PcapOptions opt;
  opt.tail_layer_bytes = -1;
  EXPECT_THROW(open_pcap(path, opt), Error);
}

// pcapng by hand: SHB, IDB (EN10MB, if_tsresol 9 = nanoseconds), two EPBs. Little-endian.
void append_block(Bytes& file, uint32_t type, const Bytes& body) {
  const uint32_t total = static_cast<uint32_t>(12 + body.size());
  append_le32(file, type);
  append_le32(file, total);
  file.insert(file.end(), body.begin(), body.end());
  append_le32(file, total);
}
Bytes epb_body(uint64_t stamp_ns, const Bytes& frame) {
  Bytes b;
  append_le32(b, 0);  // interface 0
  append_le32(b, static_cast<uint32_t>(stamp_ns >> 32));
  append_le32(b, static_cast<uint32_t>(stamp_ns));
  append_le32(b, static_cast<uint32_t>(frame.size()));
  append_le32(b, static_cast<uint32_t>(frame.size()));
  b.insert(b.end(), frame.begin(), frame.end());
  while (b.size() % 4 != 0) b.push_back(0);
  return b;
}

TEST(Pcap, PcapngReads) {
  Bytes file, shb, idb;
  append_le32(shb, 0x1A2B3C4D);                     // byte-order magic
  append16_le(shb, 1);                              // major
  append16_le(shb, 0);                              // minor
  for (int i = 0; i < 8; ++i) shb.push_back(0xFF);  // section length: unknown
  append_block(file, 0x0A0D0D0A, shb);
  append16_le(idb, 1);  // LINKTYPE_ETHERNET
  append16_le(idb, 0);
  append_le32(idb, 65535);
  append16_le(idb, 9);  // if_tsresol
  append16_le(idb, 1);
  idb.insert(idb.end(), {9, 0, 0, 0});  // 10^-9, padded
  append_le32(idb, 0);                  // opt_endofopt
  append_block(file, 1, idb);
  const Bytes p1 = payload_of(17, 1), p2 = payload_of(30, 2);
  const uint64_t t1 = 1'700'000'000'000'000'001ULL, t2 = 1'700'000'000'987'654'321ULL;
  append_block(file, 6, epb_body(t1, ethernet(ipv4_udp(p1))));
  append_block(file, 6, epb_body(t2, ethernet(ipv4_udp(p2), 0x0800, {0x8100})));

  const std::string path = temp_path("two.pcapng");
  std::ofstream(path, std::ios::binary)
      .write(reinterpret_cast<const char*>(file.data()), static_cast<std::streamsize>(file.size()));
  auto src = open_pcap(path);
  std::vector<Bytes> payloads;
  const auto packets = read_all(*src, &payloads);
  ASSERT_EQ(packets.size(), 2u);
  EXPECT_EQ(payloads[0], p1);
  EXPECT_EQ(payloads[1], p2);
  EXPECT_EQ(packets[0].capture_ns, static_cast<int64_t>(t1));
  EXPECT_EQ(packets[1].capture_ns, static_cast<int64_t>(t2));
  EXPECT_FALSE(src->stats().truncated_file);
}

TEST(Pcap, UserAndTailLayers) {
  const std::string path = temp_path("layers.pcap");
  {
    PcapWriter w(path);
    PcapRecord r;
    r.payload = payload_of(20);
    w.write(r);
    r.payload = payload_of(5);  // shorter than both layers together
    w.write(r);
    r.payload = payload_of(6);  // exactly both layers: empty sensor payload
    w.write(r);
  }
  PcapOptions opt;
  opt.user_layer_bytes = 4;
  opt.tail_layer_bytes = 2;
  auto src = open_pcap(path, opt);
  std::vector<Bytes> payloads;
  const auto packets = read_all(*src, &payloads);
  ASSERT_EQ(packets.size(), 2u);
  const Bytes whole = payload_of(20);
  EXPECT_EQ(payloads[0], Bytes(whole.begin() + 4, whole.end() - 2));
  EXPECT_EQ(packets[0].position, 1);
  EXPECT_TRUE(payloads[1].empty());
  EXPECT_EQ(packets[1].position, 3);
  EXPECT_EQ(src->stats().malformed, 1);
  EXPECT_EQ(src->stats().udp_packets, 2);
}

// ---- reading on past what libpcap refuses (pcap_recovery) ----

Bytes file_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return Bytes(std::istreambuf_iterator<char>(in), {});
}
void put_bytes(const std::string& path, const Bytes& b) {
  std::ofstream(path, std::ios::binary)
      .write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
}
uint32_t le32_at(const Bytes& b, size_t off) {
  return b[off] | (b[off + 1] << 8) | (b[off + 2] << 16) | (uint32_t{b[off + 3]} << 24);
}
void put_le32(Bytes& b, size_t off, uint32_t v) {
  for (int i = 0; i < 4; ++i) b[off + i] = static_cast<uint8_t>(v >> (8 * i));
}

// 30 records of 100-byte payloads (payload i filled with i), 1 ms apart, and their offsets.
std::vector<size_t> write_thirty(const std::string& path) {
  {
    PcapWriter w(path);
    for (int i = 0; i < 30; ++i) {
      PcapRecord r;
      r.stamp_ns = 1'700'000'000'000'000'000LL + 1'000'000LL * i;
      r.payload = payload_of(100, static_cast<uint8_t>(i));
      w.write(r);
    }
  }
  std::vector<size_t> offs;
  const Bytes b = file_bytes(path);
  for (size_t off = 24; off + 16 <= b.size(); off += 16 + le32_at(b, off + 8)) offs.push_back(off);
  return offs;
}

int64_t counter(const SourceStats& s, const std::string& k) {
  auto it = s.counters.find(k);
  return it == s.counters.end() ? 0 : it->second;
}

TEST(PcapRecovery, RecordHeaderClaimingTooMuchIsSkipped) {
  // above libpcap's maximum (it gives up) and between the snaplen and the maximum (it would read
  // the snaplen and skip the rest, the next records with it)
  for (uint32_t claim : {300000u, 70000u}) {
    SCOPED_TRACE(claim);
    const std::string path = temp_path("lying.pcap");
    const auto offs = write_thirty(path);
    Bytes b = file_bytes(path);
    put_le32(b, offs[10] + 8, claim);
    put_bytes(path, b);
    auto src = open_pcap(path);
    std::vector<Bytes> payloads;
    const auto packets = read_all(*src, &payloads);
    ASSERT_EQ(packets.size(), 29u);
    EXPECT_EQ(payloads[9], payload_of(100, 9));
    EXPECT_EQ(payloads[10], payload_of(100, 11));
    EXPECT_EQ(packets[28].capture_ns, 1'700'000'000'000'000'000LL + 29'000'000LL);
    EXPECT_EQ(counter(src->stats(), "capture_resyncs"), 1);
    EXPECT_EQ(counter(src->stats(), "capture_skipped_bytes"),
              static_cast<int64_t>(offs[11] - offs[10]));
    EXPECT_FALSE(src->stats().truncated_file);
  }
}

TEST(PcapRecovery, FirstRecordAndByteSwappedFile) {
  const std::string path = temp_path("first.pcap");
  const auto offs = write_thirty(path);
  Bytes b = file_bytes(path);
  put_le32(b, offs[0] + 8, 0xFFFFFFF0u);  // no neighbour before it to compare the time with
  put_bytes(path, b);
  auto src = open_pcap(path);
  EXPECT_EQ(read_all(*src).size(), 29u);
  EXPECT_EQ(counter(src->stats(), "capture_resyncs"), 1);

  // the same file big-endian: every header field swapped
  Bytes be = file_bytes(path);
  auto swap32 = [&be](size_t off) { std::reverse(be.begin() + off, be.begin() + off + 4); };
  for (size_t off : {0, 8, 12, 16, 20}) swap32(off);
  std::reverse(be.begin() + 4, be.begin() + 6);
  std::reverse(be.begin() + 6, be.begin() + 8);
  for (size_t off : offs)
    for (size_t f = 0; f < 16; f += 4) swap32(off + f);
  put_bytes(path, be);
  auto src2 = open_pcap(path);
  std::vector<Bytes> payloads;
  ASSERT_EQ(read_all(*src2, &payloads).size(), 29u);
  EXPECT_EQ(payloads[0], payload_of(100, 1));
  EXPECT_EQ(counter(src2->stats(), "capture_resyncs"), 1);
}

TEST(PcapRecovery, NothingPlausibleAfterTheDamageIsATruncation) {
  const std::string path = temp_path("garbage_tail.pcap");
  const auto offs = write_thirty(path);
  Bytes b = file_bytes(path);
  b.resize(offs[20]);
  put_le32(b, offs[19] + 8, 300000);
  for (int i = 0; i < 5000; ++i) b.push_back(static_cast<uint8_t>(i * 131 + 7));  // no headers
  put_bytes(path, b);
  auto src = open_pcap(path);
  EXPECT_EQ(read_all(*src).size(), 19u);
  EXPECT_TRUE(src->stats().truncated_file);
  EXPECT_NE(src->stats().truncation.find("capture ends inside record 20"), std::string::npos)
      << src->stats().truncation;
  EXPECT_EQ(counter(src->stats(), "capture_resyncs"), 0);
}

// pcapng of `ifaces` (link type, snaplen, if_tsresol byte, if_tsoffset s) and EPBs.
struct NgIface {
  uint16_t linktype;
  uint32_t snaplen;
  uint8_t tsresol;
  int64_t tsoffset_s = 0;
};
Bytes shb_block() {
  Bytes file, shb;
  append_le32(shb, 0x1A2B3C4D);
  append16_le(shb, 1);
  append16_le(shb, 0);
  for (int i = 0; i < 8; ++i) shb.push_back(0xFF);
  append_block(file, 0x0A0D0D0A, shb);
  return file;
}
void append_idb(Bytes& file, const NgIface& i) {
  Bytes idb;
  append16_le(idb, i.linktype);
  append16_le(idb, 0);
  append_le32(idb, i.snaplen);
  append16_le(idb, 9);
  append16_le(idb, 1);
  idb.insert(idb.end(), {i.tsresol, 0, 0, 0});
  if (i.tsoffset_s != 0) {
    append16_le(idb, 14);
    append16_le(idb, 8);
    append_le32(idb, static_cast<uint32_t>(i.tsoffset_s));
    append_le32(idb, static_cast<uint32_t>(static_cast<uint64_t>(i.tsoffset_s) >> 32));
  }
  append_le32(idb, 0);
  append_block(file, 1, idb);
}
void append_epb(Bytes& file, uint32_t iface, uint64_t ts, const Bytes& frame) {
  Bytes b = epb_body(ts, frame);
  put_le32(b, 0, iface);
  append_block(file, 6, b);
}

TEST(PcapRecovery, PcapngInterfacesOfDifferentSnaplenAndLinkType) {
  Bytes file = shb_block();
  append_idb(file, {1, 65535, 9});
  append_idb(file, {1, 262144, 6});                // microseconds, other snaplen
  append_idb(file, {101, 1500, 0x80 | 10, 1000});  // raw IPv4, 2^-10 s, +1000 s
  const uint64_t t = 1'700'000'000'123'456'789ULL;
  append_epb(file, 0, t, ethernet(ipv4_udp(payload_of(10, 0))));
  append_epb(file, 1, t / 1000, ethernet(ipv4_udp(payload_of(10, 1))));
  append_epb(file, 2, (uint64_t{1'700'000'000} << 10) | 512, ipv4_udp(payload_of(10, 2)));
  append_epb(file, 3, t, ethernet(ipv4_udp(payload_of(10, 3))));  // no such interface
  append_epb(file, 0, t + 5, ethernet(ipv4_udp(payload_of(10, 4))));
  const std::string path = temp_path("ifaces.pcapng");
  put_bytes(path, file);
  auto src = open_pcap(path);
  std::vector<Bytes> payloads;
  const auto packets = read_all(*src, &payloads);
  ASSERT_EQ(packets.size(), 4u);
  for (int i : {0, 1, 2}) EXPECT_EQ(payloads[i], payload_of(10, static_cast<uint8_t>(i)));
  EXPECT_EQ(payloads[3], payload_of(10, 4));
  EXPECT_EQ(packets[0].capture_ns, static_cast<int64_t>(t));
  EXPECT_EQ(packets[1].capture_ns, static_cast<int64_t>(t / 1000 * 1000));
  EXPECT_EQ(packets[2].capture_ns, 1'700'001'000'500'000'000LL);
  EXPECT_EQ(counter(src->stats(), "pcapng_fallback"), 1);
  EXPECT_EQ(counter(src->stats(), "pcapng_bad_packets"), 1);
  EXPECT_EQ(src->stats().records, 4);
  EXPECT_FALSE(src->stats().truncated_file);
}

TEST(PcapRecovery, PcapngDamagedBlockSkippedAndCutEnd) {
  Bytes file = shb_block();
  append_idb(file, {1, 65535, 9});
  std::vector<size_t> starts;
  for (int i = 0; i < 12; ++i) {
    starts.push_back(file.size());
    append_epb(file, 0, 1000 + i, ethernet(ipv4_udp(payload_of(40, static_cast<uint8_t>(i)))));
  }
  put_le32(file, starts[5] + 4, 0x00FFFFF0);  // the leading length lies
  file.resize(file.size() - 9);               // and the last block is cut
  const std::string path = temp_path("damaged.pcapng");
  put_bytes(path, file);
  auto src = open_pcap(path);
  std::vector<Bytes> payloads;
  const auto packets = read_all(*src, &payloads);
  ASSERT_EQ(packets.size(), 10u);
  EXPECT_EQ(payloads[4], payload_of(40, 4));
  EXPECT_EQ(payloads[5], payload_of(40, 6));
  EXPECT_EQ(counter(src->stats(), "capture_resyncs"), 1);
  EXPECT_EQ(counter(src->stats(), "capture_skipped_bytes"),
            static_cast<int64_t>(starts[6] - starts[5]));
  EXPECT_TRUE(src->stats().truncated_file);
  EXPECT_NE(src->stats().truncation.find("capture ends inside record 11"), std::string::npos)
      << src->stats().truncation;
}

TEST(PcapRecovery, RandomDamageStaysInBounds) {
  std::mt19937 rng(11);
  const std::string classic = temp_path("random.pcap");
  const auto offs = write_thirty(classic);
  const Bytes intact = file_bytes(classic);
  for (int trial = 0; trial < 200; ++trial) {  // header fields of a few records, maybe a cut end
    Bytes b = intact;
    for (int k = 0; k < 3; ++k)
      b[offs[rng() % offs.size()] + rng() % 16] = static_cast<uint8_t>(rng());
    if (trial % 3 == 0) b.resize(b.size() - rng() % 200);
    put_bytes(classic, b);
    auto src = open_pcap(classic);
    EXPECT_LE(read_all(*src).size(), 30u);
  }
  Bytes good = shb_block();
  append_idb(good, {1, 65535, 9});
  append_idb(good, {113, 9000, 6});
  for (int i = 0; i < 40; ++i)
    append_epb(good, static_cast<uint32_t>(i % 2), 1000 + i,
               i % 2 ? sll(ipv4_udp(payload_of(30))) : ethernet(ipv4_udp(payload_of(30))));
  const std::string path = temp_path("random.pcapng");
  for (int trial = 0; trial < 200; ++trial) {
    Bytes b = good;
    for (int k = 0; k < 6; ++k) b[28 + rng() % (b.size() - 28)] = static_cast<uint8_t>(rng());
    if (trial % 3 == 0) b.resize(b.size() - rng() % 200);
    put_bytes(path, b);
    std::unique_ptr<PacketSource> src;
    try {
      src = open_pcap(path);
    } catch (const Error&) {
      continue;
    }
    EXPECT_LE(read_all(*src).size(), 40u);
  }
}

}  // namespace
}  // namespace lidarnn
