// Live UDP path: a simulated RS-16 capture replayed over loopback into a Reader on udp://, with
// the receiver thread, the bounded queue and the decoder running at once (`make tsan` runs these
// under ThreadSanitizer). Counts, not times: frames equal to the file's, foreign hosts rejected,
// overflow counted; then the traps: a timeout kept open by rejected traffic, a filter address
// that filters nothing, a port shared with a second receiver, a queue unbounded in bytes.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <functional>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "lidarnn/error.hpp"
#include "lidarnn/reader/reader.hpp"
#include "lidarnn/sim/rs16_sim.hpp"
#include "lidarnn/source/source.hpp"
#include "lidarnn/source/udp_source.hpp"

namespace lidarnn {
namespace {

std::string sim_capture(const std::string& name, int frames) {
  sim::Rs16SimOptions o;
  o.frames = frames;
  o.seed = 5;
  const sim::SimOutput out = sim::simulate_rs16(o);
  const std::string path = ::testing::TempDir() + "lidarnn_udp_" + name + ".pcap";
  PcapWriter w(path);
  for (const PcapRecord& r : out.records) w.write(r);
  return path;
}

bool port_free(int port) {
  const int fd = socket(AF_INET, SOCK_DGRAM, 0);
  if (fd < 0) return false;
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  const bool ok = bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
  close(fd);
  return ok;
}

// A port offset with both RS-16 ports free on loopback (seeded tries, like lidarnn.io).
int free_offset(uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> off(20000, 40000);
  for (int i = 0; i < 50; ++i) {
    const int o = off(rng);
    if (port_free(sim::kRs16MsopPort + o) && port_free(sim::kRs16DifopPort + o)) return o;
  }
  ADD_FAILURE() << "no free pair of UDP ports on loopback";
  return 0;
}

struct LiveRun {
  std::vector<int64_t> valid_points;  // per frame
  Counters stats;
  ReplayResult sent;
};

// Opens udp://127.0.0.1:(6699 + offset) first (so no datagram is sent before the bind), replays
// the capture from another thread, and reads frames until 1.5 s pass without a packet.
LiveRun live(const std::string& capture, const ReplayOptions& replay, ReaderOptions opt,
             int consumer_sleep_us = 0, bool name_data_port = true) {
  opt.sensor = "rs16";
  opt.udp.timeout_s = 1.5;
  opt.udp.info_port = sim::kRs16DifopPort + replay.port_offset;
  if (name_data_port) opt.decoder.data_port = sim::kRs16MsopPort + replay.port_offset;
  opt.decoder.info_port = sim::kRs16DifopPort + replay.port_offset;
  const std::string uri =
      "udp://127.0.0.1:" + std::to_string(sim::kRs16MsopPort + replay.port_offset);
  auto reader = open_reader(uri, opt);
  LiveRun run;
  std::thread sender([&] { run.sent = replay_udp(capture, replay); });
  while (auto f = reader->next()) {
    run.valid_points.push_back(f->valid_points());
    if (consumer_sleep_us > 0)
      std::this_thread::sleep_for(std::chrono::microseconds(consumer_sleep_us));
  }
  sender.join();
  run.stats = reader->stats();
  return run;
}

std::vector<int64_t> from_file(const std::string& capture) {
  ReaderOptions opt;
  opt.sensor = "rs16";
  auto reader = open_reader(capture, opt);
  std::vector<int64_t> v;
  while (auto f = reader->next()) v.push_back(f->valid_points());
  return v;
}

// The frames read live equal the file's, with nothing dropped anywhere.
void expect_lossless(const char* name, int frames, uint32_t seed, double rate) {
  const std::string cap = sim_capture(name, frames);
  ReplayOptions r;
  r.port_offset = free_offset(seed);
  r.rate = rate;
  const LiveRun run = live(cap, r, ReaderOptions{});
  EXPECT_EQ(run.valid_points, from_file(cap));
  EXPECT_GT(run.sent.sent, 0);
  EXPECT_EQ(run.stats.at("udp_queue_overflow"), 0);
  EXPECT_EQ(run.stats.at("udp_kernel_drops"), 0);
  EXPECT_EQ(run.stats.at("udp_rejected_source"), 0);
}

TEST(Udp, LoopbackAtSensorRateEqualsFile) { expect_lossless("rate1", 4, 11, 1.0); }

TEST(Udp, TenTimesSensorRateLosesNothing) { expect_lossless("rate10", 8, 12, 10.0); }

TEST(Udp, ForeignHostRejectedAndCounted) {
  const std::string cap = sim_capture("foreign", 2);
  ReplayOptions r;
  r.port_offset = free_offset(13);
  r.rate = 0;                   // flat out
  r.source_host = "127.0.0.2";  // Linux routes all of 127/8 to loopback
  ReaderOptions opt;
  opt.udp.sensor_address = "127.0.0.1";
  const LiveRun run = live(cap, r, opt);
  EXPECT_TRUE(run.valid_points.empty());
  const int64_t dropped = run.stats.at("udp_kernel_drops") + run.stats.at("udp_queue_overflow");
  EXPECT_EQ(run.stats.at("udp_rejected_source") + dropped, run.sent.sent);
  EXPECT_GT(run.stats.at("udp_rejected_source"), 0);
}

TEST(Udp, SlowConsumerOverflowsTheQueueCountedNotCrashed) {
  const std::string cap = sim_capture("slow", 6);
  ReplayOptions r;
  r.port_offset = free_offset(14);
  r.rate = 0;
  ReaderOptions opt;
  opt.udp.queue_packets = 16;
  const LiveRun run = live(cap, r, opt, /*consumer_sleep_us=*/200000);
  const int64_t received = run.stats.at("data_packets") + run.stats.at("info_packets");
  const int64_t lost = run.stats.at("udp_queue_overflow") + run.stats.at("udp_kernel_drops");
  EXPECT_GT(run.stats.at("udp_queue_overflow"), 0);
  EXPECT_LE(received, run.sent.sent);
  EXPECT_EQ(received + lost, run.sent.sent);
}

TEST(Udp, BadUrisAreClearErrors) {
  ReaderOptions opt;
  EXPECT_THROW(open_reader("udp://127.0.0.1:notaport", opt), Error);
  EXPECT_THROW(open_reader("udp://127.0.0.1:70000", opt), Error);
  EXPECT_THROW(open_reader("udp://no.such.host.invalid:6699", opt), Error);
}

// A port free on loopback (seeded tries).
int free_port(uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> port(20000, 60000);
  for (int i = 0; i < 50; ++i) {
    const int p = port(rng);
    if (port_free(p)) return p;
  }
  ADD_FAILURE() << "no free UDP port on loopback";
  return 0;
}

std::string loopback_uri(int port) { return "udp://127.0.0.1:" + std::to_string(port); }

// A sender socket on `from` (127.0.0.2 plays a foreign host: Linux routes 127/8 to loopback).
class Sender {
 public:
  explicit Sender(const char* from = "127.0.0.1") : fd_(socket(AF_INET, SOCK_DGRAM, 0)) {
    sockaddr_in a{};
    a.sin_family = AF_INET;
    inet_pton(AF_INET, from, &a.sin_addr);
    EXPECT_EQ(bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a), 0) << "bind " << from;
  }
  ~Sender() { close(fd_); }
  void send(int port, const std::vector<uint8_t>& bytes) const {
    sockaddr_in to{};
    to.sin_family = AF_INET;
    to.sin_port = htons(static_cast<uint16_t>(port));
    to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    EXPECT_EQ(
        sendto(fd_, bytes.data(), bytes.size(), 0, reinterpret_cast<sockaddr*>(&to), sizeof to),
        static_cast<ssize_t>(bytes.size()));
  }

 private:
  int fd_;
};

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

// Rejected datagrams (20 a second from another host) must not keep a timeout from ending.
TEST(Udp, TimeoutCountsAcceptedTrafficOnly) {
  const int port = free_port(21);
  ReaderOptions opt;
  opt.udp.sensor_address = "127.0.0.1";
  opt.udp.timeout_s = 0.5;
  auto reader = open_reader(loopback_uri(port), opt);
  std::atomic<bool> stop{false};
  std::thread foreign([&] {
    Sender s("127.0.0.2");
    for (int i = 0; i < 80 && !stop; ++i) {  // 4 s at most
      s.send(port, std::vector<uint8_t>(100, 0xAB));
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  });
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(reader->next().has_value());
  const double waited_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  stop = true;
  foreign.join();
  EXPECT_LT(waited_s, 1.5) << "the rejected datagrams kept the 0.5 s timeout open";
  EXPECT_GT(reader->stats().at("udp_rejected_source"), 0);
}

TEST(Udp, SensorAddressThatMatchesNoSenderIsAnError) {
  const int port = free_port(22);
  for (const char* addr : {"0.0.0.0", "255.255.255.255", "239.1.2.3"}) {
    UdpOptions opt;
    opt.sensor_address = addr;
    const std::string e = error_of([&] { open_udp(loopback_uri(port), opt); });
    EXPECT_NE(e.find(std::string("sensor_address ") + addr), std::string::npos)
        << addr << ": " << e;
    EXPECT_NE(e.find("never a sender"), std::string::npos) << e;
  }
}

// udp://HOST:PORT on another port than 6699/2368 decodes, without naming data_port too.
TEST(Udp, UriPortIsTheDataPort) {
  const std::string cap = sim_capture("uriport", 3);
  ReplayOptions r;
  r.port_offset = free_offset(23);  // data on 6699 + offset: not a sensor's default port
  r.rate = 10;
  ReaderOptions opt;
  opt.decoder.info_port = sim::kRs16DifopPort + r.port_offset;
  const LiveRun run = live(cap, r, opt, 0, /*name_data_port=*/false);
  EXPECT_EQ(run.valid_points, from_file(cap));
  EXPECT_EQ(run.stats.at("foreign"), 0);
  ReaderOptions other;
  other.decoder.data_port = 6699;
  const std::string e = error_of([&] { open_reader(loopback_uri(7000), other); });
  EXPECT_NE(e.find("data_port is 6699"), std::string::npos) << e;
}

TEST(Udp, PortInUseIsRefused) {
  const int port = free_port(24);
  auto first = open_udp(loopback_uri(port), UdpOptions{});
  const std::string e = error_of([&] { open_udp(loopback_uri(port), UdpOptions{}); });
  EXPECT_NE(e.find("UDP port " + std::to_string(port) + " on 127.0.0.1 is in use"),
            std::string::npos)
      << "a second receiver bound the port: " << e;
  const std::string any =
      error_of([&] { open_udp("udp://0.0.0.0:" + std::to_string(port), UdpOptions{}); });
  EXPECT_NE(any.find("is in use"), std::string::npos) << any;
}

int64_t rss_bytes() {
  std::ifstream f("/proc/self/statm");
  int64_t size = 0, resident = 0;
  f >> size >> resident;
  return resident * sysconf(_SC_PAGESIZE);
}

#if defined(__SANITIZE_THREAD__) || defined(__SANITIZE_ADDRESS__)
constexpr bool kSanitized = true;  // shadow memory and quarantine: RSS says nothing here
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer) || __has_feature(address_sanitizer)
constexpr bool kSanitized = true;
#else
constexpr bool kSanitized = false;
#endif
#else
constexpr bool kSanitized = false;
#endif

// Datagrams of the largest accepted size meet the byte bound long before the entry bound.
TEST(Udp, IntakeQueueBoundedInBytes) {
  UdpOptions opt;
  opt.queue_packets = 1 << 20;
  opt.queue_bytes = 1 << 20;
  auto in = make_udp_intake("udp://127.0.0.1:7000", opt);
  const std::vector<uint8_t> payload(kUdpMaxPayloadBytes, 0x5A);
  UdpDatagram d;
  d.data = payload.data();
  d.size = payload.size();
  d.src_ip = 0x7F000001;
  d.dst_port = 7000;
  for (int i = 0; i < 5000; ++i) in->receive(d);
  const int64_t fits = (1 << 20) / (kUdpMaxPayloadBytes + kUdpEntryOverheadBytes);
  const UdpCounters c = in->counters();
  EXPECT_EQ(c.queue_overflow, 5000 - fits);
  EXPECT_LE(c.queue_peak_bytes, 1 << 20);
  in->finish();
  Packet p;
  int64_t handed = 0;
  while (in->next(p)) handed += p.size == payload.size();
  EXPECT_EQ(handed, fits);
  EXPECT_EQ(in->stats().records, 5000);
  const std::string e = error_of([] {
    UdpOptions tiny;
    tiny.queue_bytes = 100;
    make_udp_intake("udp://127.0.0.1:7000", tiny);
  });
  EXPECT_NE(e.find("holds no datagram"), std::string::npos) << e;
}

// 48,000 datagrams of 2 KB (98 MB) flood a receiver nobody reads: the queue stops at its 32 MiB
// (dropping, counted) and the process grows by less than 64 MiB.
TEST(Udp, FloodWithoutConsumerStaysBoundedInBytes) {
  const int port = free_port(25);
  UdpOptions opt;
  opt.queue_packets = 1 << 20;  // the entry bound out of the way
  const int64_t rss0 = rss_bytes();
  auto src = open_udp(loopback_uri(port), opt);
  const std::vector<uint8_t> payload(kUdpMaxPayloadBytes, 0xC3);
  Sender s;
  int64_t sent = 0;
  for (int burst = 0; burst < 1500; ++burst) {
    for (int i = 0; i < 32; ++i, ++sent) s.send(port, payload);
    // let the receiver thread keep up, so the datagrams reach the queue, not the kernel's drop
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::milliseconds(20);
    while (src->stats().records + udp_counters(*src)->kernel_drops < sent &&
           std::chrono::steady_clock::now() < give_up)
      std::this_thread::sleep_for(std::chrono::microseconds(100));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  const int64_t growth = rss_bytes() - rss0;
  const UdpCounters c = *udp_counters(*src);
  const int64_t received = src->stats().records;
  EXPECT_GT(received, 40000) << "the flood mostly missed the receiver";
  EXPECT_LE(c.queue_peak_bytes, static_cast<int64_t>(opt.queue_bytes));
  EXPECT_GT(c.queue_overflow, 0);
  const int64_t queued = static_cast<int64_t>(opt.queue_bytes) /
                         static_cast<int64_t>(kUdpMaxPayloadBytes + kUdpEntryOverheadBytes);
  EXPECT_EQ(c.queue_overflow, received - queued);
  if (!kSanitized) EXPECT_LT(growth, int64_t{64} << 20) << "RSS grew by " << growth << " bytes";
  std::printf(
      "flood: %lld sent, %lld received, %lld queued, %lld dropped at the queue, "
      "%lld by the kernel; RSS +%.1f MiB\n",
      static_cast<long long>(sent), static_cast<long long>(received),
      static_cast<long long>(queued), static_cast<long long>(c.queue_overflow),
      static_cast<long long>(c.kernel_drops), growth / 1048576.0);
}

}  // namespace
}  // namespace lidarnn
