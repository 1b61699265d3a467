#include "lidarnn/sim/rs16_sim.hpp"

#include <algorithm>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <random>

#include "lidarnn/error.hpp"
#include "lidarnn/sim/scene.hpp"

namespace lidarnn::sim {
namespace {

constexpr double kDeg = M_PI / 180.0;

void put_be16(uint8_t* p, unsigned v) {
  p[0] = static_cast<uint8_t>(v >> 8);
  p[1] = static_cast<uint8_t>(v);
}

// YMD time field (spec §2.2): year-2000, month, day, hour, minute, second, BE ms, BE us; UTC.
void put_ymd_utc(uint8_t* p, int64_t stamp_ns) {
  const int64_t ns_per_s = 1000000000;
  const time_t sec = static_cast<time_t>(stamp_ns / ns_per_s);
  const int64_t sub_ns = stamp_ns % ns_per_s;
  std::tm tm{};
  if (stamp_ns < 0 || !gmtime_r(&sec, &tm) || tm.tm_year < 100 || tm.tm_year > 355)
    throw Error("RS-16 simulator: stamp " + std::to_string(stamp_ns) +
                " ns is outside the packet time field (years 2000-2255)");
  p[0] = static_cast<uint8_t>(tm.tm_year - 100);
  p[1] = static_cast<uint8_t>(tm.tm_mon + 1);
  p[2] = static_cast<uint8_t>(tm.tm_mday);
  p[3] = static_cast<uint8_t>(tm.tm_hour);
  p[4] = static_cast<uint8_t>(tm.tm_min);
  p[5] = static_cast<uint8_t>(tm.tm_sec);
  put_be16(p + 6, static_cast<unsigned>(sub_ns / 1000000));
  put_be16(p + 8, static_cast<unsigned>(sub_ns / 1000 % 1000));
}

// The elevation as the DIFOP carries it (0.0001 deg steps), so rays match what a decoder reads.
double difop_vertical_deg(double w_deg) {
  return std::copysign(std::round(std::abs(w_deg) * 1e4) / 1e4, w_deg);
}

void validate(const Rs16SimOptions& o) {
  auto fail = [](const std::string& what) { throw Error("RS-16 simulator: " + what); };
  if (o.vertical_deg.size() != 16) fail("vertical_deg needs 16 angles");
  for (int c = 0; c < 16; ++c) {
    const double w = o.vertical_deg[c];
    // The DIFOP has no sign: decoders take c0-c7 as negative and c8-c15 as positive.
    if (!std::isfinite(w) || std::abs(w) >= 90 || (c < 8 ? w > 0 : w < 0))
      fail("vertical_deg[" + std::to_string(c) + "] = " + std::to_string(w) +
           " breaks the RS-16 convention (c0-c7 <= 0, c8-c15 >= 0, |w| < 90)");
  }
  if (!(o.rpm >= 60 && o.rpm <= 1200)) fail("rpm must be in 60..1200");
  if (o.frames < 1) fail("frames must be >= 1");
  if (!(o.distance_resolution_m > 0)) fail("distance_resolution_m must be > 0");
  if (!(o.min_range_m >= 0 && o.max_range_m > o.min_range_m)) fail("bad range gate");
  if (!(o.difop_period_s > 0)) fail("difop_period_s must be > 0");
  if (!(o.noise_m >= 0)) fail("noise_m must be >= 0");
  if (!std::isfinite(o.start_azimuth_deg)) fail("start_azimuth_deg must be finite");
}

// Portable Gaussian (std::normal_distribution differs between standard libraries).
class Gauss {
 public:
  explicit Gauss(uint32_t seed) : rng_(seed) {}
  double operator()() {
    const double u1 = (rng_() + 1.0) / 4294967297.0;  // (0, 1]: log is finite
    const double u2 = rng_() / 4294967296.0;
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
  }

 private:
  std::mt19937 rng_;
};

}  // namespace

int rs16_azimuth_step_cdeg(double rpm) {
  int rps = static_cast<int>(rpm) / 60;
  if (rps == 0) rps = 10;  // rs_driver's fallback
  return static_cast<int>(std::lround(36000.0 * rps * 55.5e-6));
}

uint16_t rs16_slot_azimuth_cdeg(const std::array<uint16_t, 12>& az, int block, int slot, bool dual,
                                int step_cdeg) {
  const int fallback = dual ? step_cdeg : 2 * step_cdeg;
  int delta = fallback;
  if (block < 11) {
    delta = (az[block + 1] - az[block] + 36000) % 36000;
    if (delta > 100) delta = fallback;  // blind-zone jump
  }
  // frac(s) in exact integers (units of 0.1 us), so trunc has no rounding ambiguity.
  const int c = slot % 16;
  const int num = dual ? 28 * c : 555 * (slot / 16) + 28 * c;
  const int den = dual ? 555 : 1110;
  return static_cast<uint16_t>((az[block] + delta * num / den) % 36000);
}

std::vector<uint8_t> make_rs16_msop(const std::array<Rs16Block, 12>& blocks, int64_t stamp_ns,
                                    double temperature_c) {
  std::vector<uint8_t> p(kRs16PayloadBytes, 0);
  const uint8_t id[8] = {0x55, 0xAA, 0x05, 0x0A, 0x5A, 0xA5, 0x50, 0xA0};
  std::copy(id, id + 8, p.begin());
  put_ymd_utc(&p[20], stamp_ns);
  p[30] = 0x01;  // RS-16 model flag
  // Temperature: sign-magnitude in 1/16 C, low 5 bits in b38[7:3], rest in b39[6:0] (spec §2.2).
  const long t16 = std::lround(std::abs(temperature_c) * 16.0);
  p[38] = static_cast<uint8_t>((t16 % 32) << 3);
  p[39] = static_cast<uint8_t>(((t16 / 32) & 0x7F) | (temperature_c < 0 ? 0x80 : 0));
  for (int b = 0; b < 12; ++b) {
    uint8_t* q = &p[42 + 100 * b];
    q[0] = 0xFF;
    q[1] = 0xEE;
    put_be16(q + 2, blocks[b].azimuth_cdeg);
    for (int s = 0; s < 32; ++s) {
      put_be16(q + 4 + 3 * s, blocks[b].raw[s]);
      q[6 + 3 * s] = blocks[b].intensity[s];
    }
  }
  p[1246] = 0x00;
  p[1247] = 0xFF;
  return p;
}

std::vector<uint8_t> make_rs16_difop(const Rs16SimOptions& opt, int64_t stamp_ns) {
  validate(opt);
  std::vector<uint8_t> p(kRs16PayloadBytes, 0);
  const uint8_t id[8] = {0xA5, 0xFF, 0x00, 0x5A, 0x11, 0x11, 0x55, 0x55};
  std::copy(id, id + 8, p.begin());
  put_be16(&p[8], static_cast<unsigned>(opt.rpm));  // decoders derive D from this integer
  const uint8_t ips[8] = {192, 168, 1, 200, 192, 168, 1, 102};
  std::copy(ips, ips + 8, &p[10]);
  const uint8_t mac[6] = {0x40, 0x2C, 0x76, 0x08, 0x4A, 0xCC};
  std::copy(mac, mac + 6, &p[18]);
  put_be16(&p[24], kRs16MsopPort);
  put_be16(&p[26], kRs16MsopPort);
  put_be16(&p[28], kRs16DifopPort);
  put_be16(&p[30], kRs16DifopPort);
  put_be16(&p[32], 0);      // FOV start
  put_be16(&p[34], 36000);  // FOV end: full circle, no blind zone
  // Firmware revisions. TOP_FRM bytes 41-43 = 55 AA 5A is one of ros_rslidar's "1 cm" patterns,
  // written only when the simulated resolution is 1 cm; BOT_FRM >= 08 02 09 supports dual return.
  const bool one_cm = opt.distance_resolution_m == 0.01;
  const uint8_t top[5] = {0x06, static_cast<uint8_t>(one_cm ? 0x55 : 0x23),
                          static_cast<uint8_t>(one_cm ? 0xAA : 0x06),
                          static_cast<uint8_t>(one_cm ? 0x5A : 0x06), 0xA0};
  const uint8_t bot[5] = {0x08, 0x02, 0x09, 0x01, 0xF0};
  std::copy(top, top + 5, &p[40]);
  std::copy(bot, bot + 5, &p[45]);
  p[291] = 0xC1;  // intensity mode 3: calibrated reflectivity
  const uint8_t sn[6] = {0x00, 0x16, 0x00, 0x00, 0x00, 0x01};
  std::copy(sn, sn + 6, &p[292]);
  p[300] = opt.dual ? 0x00 : 0x01;  // dual / strongest
  put_ymd_utc(&p[303], stamp_ns);
  for (int c = 0; c < 16; ++c) {
    const long v = std::lround(std::abs(opt.vertical_deg[c]) * 1e4);  // 0.0001 deg, no sign
    p[1165 + 3 * c] = static_cast<uint8_t>(v >> 16);
    p[1166 + 3 * c] = static_cast<uint8_t>(v >> 8);
    p[1167 + 3 * c] = static_cast<uint8_t>(v);
  }
  p[1246] = 0x0F;
  p[1247] = 0xF0;
  return p;
}

Trajectory rs16_trajectory(const Rs16SimOptions& opt) {
  return drive_trajectory(opt.speed_mps, opt.yaw_rate_dps, opt.wobble_deg);
}

namespace {

using StampedPoses = std::vector<std::pair<int64_t, Eigen::Isometry3d>>;

// Merges two time-ordered pose lists; a stamp in both appears once (the first list's pose).
StampedPoses merge_poses(const StampedPoses& a, const StampedPoses& b) {
  StampedPoses merged;
  merged.reserve(a.size() + b.size());
  size_t i = 0, j = 0;
  while (i < a.size() || j < b.size()) {
    const bool take_a = j == b.size() || (i < a.size() && a[i].first <= b[j].first);
    const auto& next = take_a ? a[i++] : b[j++];
    if (merged.empty() || merged.back().first != next.first) merged.push_back(next);
  }
  return merged;
}

// One run of the simulator: the motor clock, the rays, and the packets in time order.
class Rs16Run {
 public:
  explicit Rs16Run(const Rs16SimOptions& opt)
      : opt_(opt),
        scene_(Scene::make(opt.scene, opt.seed)),
        traj_(rs16_trajectory(opt)),
        noise_(opt.seed ^ 0x9E3779B9u),  // independent of the scene's stream
        dual_(opt.dual),
        step_cdeg_(rs16_azimuth_step_cdeg(opt.rpm)),
        packet_ns_((opt.dual ? 12 : 24) * kRs16FiringNs),
        difop_period_ns_(std::llround(opt.difop_period_s * 1e9)),
        cdeg_per_ns_(36000.0 * opt.rpm / 60.0 * 1e-9) {
    start_cdeg_ = std::fmod(opt.start_azimuth_deg * 100.0, 36000.0);
    if (start_cdeg_ < 0) start_cdeg_ += 36000.0;
    // Frame k starts at the motor's k-th multiple of 360 deg; the last packet holds the block
    // that starts frame k0 + frames, which is what closes the last complete frame in a decoder.
    k0_ = start_cdeg_ > 0 ? 1 : 0;
    end_cdeg_ = 36000 * (k0_ + opt.frames);
    for (int c = 0; c < 16; ++c) {
      const double w = difop_vertical_deg(opt.vertical_deg[c]) * kDeg;
      cos_w_[c] = std::cos(w);
      sin_w_[c] = std::sin(w);
    }
  }

  SimOutput run() {
    SimOutput out;
    int64_t next_difop_ns = opt_.start_ns + (opt_.difop_first ? 0 : difop_period_ns_);
    for (int64_t k = 0;; ++k) {
      const int64_t t_pkt = opt_.start_ns + k * packet_ns_;
      for (; next_difop_ns <= t_pkt; next_difop_ns += difop_period_ns_)
        out.records.push_back(
            record(next_difop_ns, kRs16DifopPort, make_rs16_difop(opt_, next_difop_ns)));
      if (append_msop(t_pkt, out)) break;
    }
    out.poses = merge_poses(out.poses, frame_poses());
    return out;
  }

 private:
  static PcapRecord record(int64_t stamp_ns, uint16_t port, std::vector<uint8_t> payload) {
    PcapRecord r;
    r.stamp_ns = stamp_ns;
    r.src_port = r.dst_port = port;
    r.payload = std::move(payload);
    return r;
  }

  double motor_cdeg(int64_t t_ns) const {  // unwrapped, clockwise
    return start_cdeg_ + cdeg_per_ns_ * static_cast<double>(t_ns - opt_.start_ns);
  }

  Eigen::Isometry3d pose_at(int64_t t_ns) const {
    return traj_.T_world_sensor(static_cast<double>(t_ns - opt_.start_ns) * 1e-9);
  }

  uint16_t quantise(double measured_m) const {
    if (!(measured_m >= opt_.min_range_m && measured_m <= opt_.max_range_m)) return 0;
    return static_cast<uint16_t>(
        std::min<long long>(65535, std::llround(measured_m / opt_.distance_resolution_m)));
  }

  // One MSOP packet being filled.
  struct Packet {
    int64_t stamp_ns = 0;  // first firing
    int64_t record = 0;    // index into SimOutput::records
    std::array<uint16_t, 12> az{};
    std::array<Rs16Block, 12> blocks{};
  };

  // One MSOP packet starting at t_pkt, its points and (if asked) its pose. True when it holds
  // the block that closes the last frame.
  bool append_msop(int64_t t_pkt, SimOutput& out) {
    Packet pkt;
    pkt.stamp_ns = t_pkt;
    pkt.record = static_cast<int64_t>(out.records.size());
    bool last_packet = false;
    for (int b = 0; b < 12; ++b) {
      const long long a = std::llround(motor_cdeg(t_pkt + (dual_ ? b : 2 * b) * kRs16FiringNs));
      pkt.az[b] = static_cast<uint16_t>(a % 36000);
      pkt.blocks[b].azimuth_cdeg = pkt.az[b];
      if (a >= end_cdeg_) last_packet = true;
    }
    for (int b = 0; b < 12; ++b)
      for (int firing = 0; firing < (dual_ ? 1 : 2); ++firing)
        for (int c = 0; c < 16; ++c) fire_slot(pkt, b, firing, c, out);
    out.records.push_back(
        record(t_pkt, kRs16MsopPort, make_rs16_msop(pkt.blocks, t_pkt, opt_.temperature_c)));
    if (opt_.pose_every_packet) out.poses.emplace_back(t_pkt, pose_at(t_pkt));
    return last_packet;
  }

  // Casts laser c of one firing of block b, writes its echoes into the block and the points.
  void fire_slot(Packet& pkt, int b, int firing, int c, SimOutput& out) {
    const int slot = 16 * firing + c;
    const int64_t t_ns =
        pkt.stamp_ns + ((dual_ ? b : 2 * b + firing) * kRs16FiringNs) + c * kRs16ChannelNs;
    const uint16_t alpha = rs16_slot_azimuth_cdeg(pkt.az, b, slot, dual_, step_cdeg_);
    const double a = alpha * 0.01 * kDeg;
    const Eigen::Vector3d dir_s(cos_w_[c] * std::cos(a), -cos_w_[c] * std::sin(a), sin_w_[c]);
    const Eigen::Vector3d lens_s(opt_.rx_m * std::cos(a), -opt_.rx_m * std::sin(a), 0);
    const Eigen::Isometry3d T = pose_at(t_ns);
    const Hit h = scene_.raycast(T * lens_s, T.linear() * dir_s, opt_.max_range_m);
    if (h.count == 0) return;

    // Echoes per slot half: dual = (first, second or first again: one echo fills both halves),
    // single = the strongest.
    Echo echoes[2];
    int n_echoes = 1;
    if (dual_) {
      echoes[0] = h.first;
      echoes[1] = h.count == 2 ? h.second : h.first;
      n_echoes = 2;
    } else {
      echoes[0] = h.strongest();
    }
    uint16_t raws[2] = {0, 0};
    for (int j = 0; j < n_echoes; ++j) {
      if (j == 1 && h.count == 1) {
        raws[1] = raws[0];  // the same echo, the same measurement
      } else {
        const double noise_m = opt_.noise_m > 0 ? opt_.noise_m * noise_() : 0.0;
        raws[j] = quantise(echoes[j].range_m + noise_m);
      }
      if (raws[j] == 0) continue;
      const int s = dual_ ? 16 * j + c : slot;
      pkt.blocks[b].raw[s] = raws[j];
      pkt.blocks[b].intensity[s] = echoes[j].intensity;
      const double r = echoes[j].range_m;
      const Eigen::Vector3d xyz = r * dir_s + lens_s;
      out.points.push_back({t_ns,
                            alpha,
                            static_cast<uint8_t>(c),
                            static_cast<uint8_t>(j),
                            r,
                            raws[j],
                            echoes[j].intensity,
                            {xyz.x(), xyz.y(), xyz.z()},
                            pkt.record,
                            b,
                            s});
    }
  }

  // T_world_sensor at the frames + 1 motor crossings of 0 deg that bound the complete frames.
  StampedPoses frame_poses() const {
    StampedPoses poses;
    for (int64_t k = k0_; k <= k0_ + opt_.frames; ++k) {
      const int64_t t_ns =
          opt_.start_ns +
          std::llround((36000.0 * static_cast<double>(k) - start_cdeg_) / cdeg_per_ns_);
      poses.emplace_back(t_ns, pose_at(t_ns));
    }
    return poses;
  }

  const Rs16SimOptions& opt_;
  const Scene scene_;
  const Trajectory traj_;
  Gauss noise_;
  const bool dual_;
  const int step_cdeg_;
  const int64_t packet_ns_, difop_period_ns_;
  const double cdeg_per_ns_;
  double start_cdeg_ = 0;
  int64_t k0_ = 0, end_cdeg_ = 0;
  std::array<double, 16> cos_w_{}, sin_w_{};
};

}  // namespace

SimOutput simulate_rs16(const Rs16SimOptions& opt) {
  validate(opt);
  return Rs16Run(opt).run();
}

void write_tum(const std::string& path,
               const std::vector<std::pair<int64_t, Eigen::Isometry3d>>& poses) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (!f) throw Error("cannot write trajectory file '" + path + "'");
  bool ok = true;
  for (const auto& [stamp_ns, T] : poses) {
    Eigen::Quaterniond q(T.rotation());
    if (q.w() < 0) q.coeffs() = -q.coeffs();  // one canonical sign
    // + 0.0 turns -0 into 0, so identical poses print identically.
    const Eigen::Vector3d t = T.translation() + Eigen::Vector3d::Zero();
    q.coeffs() += Eigen::Vector4d::Zero();
    // Seconds printed from the integer so all 9 decimals are exact (a double holds ~16 digits).
    const int64_t sec = stamp_ns / 1000000000, frac = stamp_ns % 1000000000;
    ok = ok && std::fprintf(f, "%s%" PRId64 ".%09" PRId64 " %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n",
                            stamp_ns < 0 && sec == 0 ? "-" : "", sec, frac < 0 ? -frac : frac,
                            t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w()) > 0;
  }
  ok = std::fclose(f) == 0 && ok;
  if (!ok) throw Error("error writing trajectory file '" + path + "'");
}

}  // namespace lidarnn::sim
