// Live UDP path: a simulated RS-16 capture replayed over loopback into a Reader on udp://, with
// the receiver thread, the bounded queue and the decoder running at once (`make tsan` runs these
// under ThreadSanitizer). Counts, not times: frames equal to the file's, foreign hosts rejected,
// overflow counted.
#include <gtest/gtest.h>

#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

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
             int consumer_sleep_us = 0) {
  opt.sensor = "rs16";
  opt.udp.timeout_s = 1.5;
  opt.udp.info_port = sim::kRs16DifopPort + replay.port_offset;
  opt.decoder.msop_port = sim::kRs16MsopPort + replay.port_offset;
  opt.decoder.difop_port = sim::kRs16DifopPort + replay.port_offset;
  const std::string uri =
      "udp://127.0.0.1:" + std::to_string(sim::kRs16MsopPort + replay.port_offset);
  auto reader = open_reader(uri, opt);
  LiveRun run;
  std::thread sender([&] { run.sent = replay_udp(capture, replay); });
  while (auto f = reader->next()) {
    run.valid_points.push_back(f->valid_points());
    if (consumer_sleep_us > 0) std::this_thread::sleep_for(std::chrono::microseconds(consumer_sleep_us));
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
  r.rate = 0;                     // flat out
  r.source_host = "127.0.0.2";    // Linux routes all of 127/8 to loopback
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

}  // namespace
}  // namespace lidarnn
