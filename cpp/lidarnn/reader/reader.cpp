#include "lidarnn/reader/reader.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>

#include <sys/stat.h>

#include "lidarnn/error.hpp"
#include "lidarnn/sensors/ouster/ouster.hpp"
#include "lidarnn/source/raw_payload.hpp"
#include "lidarnn/source/udp_source.hpp"
#include "lidarnn/sensors/robosense/rs_common.hpp"

namespace lidarnn {

namespace {
Packet with_data(Packet meta, const std::vector<uint8_t>& bytes) {
  meta.data = bytes.data();
  meta.size = bytes.size();
  return meta;
}
}  // namespace

void UnknownTraffic::add(const Packet& p) {
  bytes_min = packets == 0 ? p.size : std::min(bytes_min, p.size);
  bytes_max = std::max(bytes_max, p.size);
  ++packets;
  auto it = ports.find(p.dst_port);
  if (it != ports.end())
    ++it->second;
  else if (ports.size() < kMaxPortsSeen)
    ports[p.dst_port] = 1;
  else
    ++ports[-1];
}

Reader::Reader(std::unique_ptr<PacketSource> src, ReaderOptions opt)
    : src_(std::move(src)), opt_(std::move(opt)) {
  for (const char* k :
       {"packets", "data_packets", "info_packets", "foreign", "malformed", "points"})
    counts_[k] = 0;  // always reported, even when zero
  if (opt_.decoder.time_source != "sensor" && opt_.decoder.time_source != "capture")
    throw Error("time_source must be 'sensor' or 'capture', not '" + opt_.decoder.time_source +
                "'");
  if (!(opt_.split_deg >= 0 && opt_.split_deg < 360))
    throw Error("split_deg must be in [0, 360), got " + std::to_string(opt_.split_deg));
  if (!opt_.decoder.metadata.empty() && opt_.sensor != "auto" && opt_.sensor != "ouster")
    throw Error("option 'metadata' is Ouster sensor metadata; sensor '" + opt_.sensor +
                "' takes none");
  // Ouster packets carry no magic: metadata given (or found beside the capture) names them
  if (opt_.sensor != "auto" || !opt_.decoder.metadata.empty()) {
    decoder_ = find_sensor(opt_.sensor == "auto" ? "ouster" : opt_.sensor).make(opt_.decoder);
  }
}

bool Reader::accept_port(const Packet& p) const {
  // any port asked for, or a source without ports (bags, raw payload files)
  if (opt_.decoder.data_port < 0 || p.dst_port == 0) return true;
  auto ok = [&](int port) { return port != 0 && p.dst_port == port; };
  if (decoder_) {
    const auto [data, info] = decoder_->default_ports();
    const int d = opt_.decoder.data_port > 0 ? opt_.decoder.data_port : data;
    const int i = opt_.decoder.info_port > 0 ? opt_.decoder.info_port : info;
    return ok(d) || ok(i);
  }
  if (opt_.decoder.data_port > 0 || opt_.decoder.info_port > 0)
    return ok(opt_.decoder.data_port) || ok(opt_.decoder.info_port);
  // not detected yet: any registered sensor's default ports
  for (const auto& e : sensor_registry())
    if (ok(e.data_port) || ok(e.info_port)) return true;
  return false;
}

void Reader::handle(const Packet& p) {
  counts_["packets"] += 1;
  if (!accept_port(p)) {
    counts_["foreign"] += 1;
    unknown_.add(p);
    return;
  }
  if (!decoder_) {
    for (const auto& e : sensor_registry()) {
      if (e.detect(p.data, p.size)) {
        decoder_ = e.make(opt_.decoder);
        break;
      }
    }
    if (!decoder_) {
      // Info packets (DIFOP) do not name the model: keep them for the decoder to come.
      if (robosense::is_difop(p.data, p.size)) {
        if (info_before_detect_.size() < kMaxInfoBeforeDetect)
          info_before_detect_.push_back({p, std::vector<uint8_t>(p.data, p.data + p.size)});
        else
          counts_["info_before_detect_dropped"] += 1;
      } else {
        counts_["foreign"] += 1;
        unknown_.add(p);
      }
      return;
    }
    for (const Waiting& w : info_before_detect_) feed(with_data(w.meta, w.bytes));
    info_before_detect_.clear();
  } else if (opt_.sensor != "auto" && override_checks_ < kOverrideChecks) {
    check_override(p);
  }
  feed(p);
}

void Reader::check_override(const Packet& p) {
  ++override_checks_;
  if (find_sensor(opt_.sensor).detect(p.data, p.size)) return;
  for (const auto& e : sensor_registry())
    if (opt_.sensor != e.name && e.detect(p.data, p.size)) {
      counts_[std::string("sensor_override_looks_like_") + e.name] += 1;
      return;
    }
}

namespace {
// Decoders call the sink only once calibrated; before that firings have nowhere to go.
struct NoSink final : FiringSink {
  void on_firing(const Firing&) override {}
};
}  // namespace

void Reader::count(PacketKind k) {
  static const char* names[] = {"data_packets", "info_packets", "foreign", "malformed"};
  counts_[names[static_cast<int>(k)]] += 1;
}

void Reader::feed(const Packet& p) {
  if (decoder_->calibrated() && waiting_.empty()) {
    on_calibrated();
    const PacketKind k = decoder_->feed(p, *frames_);
    if (k == PacketKind::kForeign) unknown_.add(p);
    count(k);
    return;
  }
  if (decoder_->calibrated()) {  // still replaying: behind the waiting packets, in order
    wait_for_calibration(p);
    return;
  }
  NoSink none;
  const PacketKind k = decoder_->feed(p, none);
  if (k == PacketKind::kForeign) unknown_.add(p);
  if (k == PacketKind::kData)
    wait_for_calibration(p);
  else
    count(k);
}

void Reader::wait_for_calibration(const Packet& p) {
  waiting_.push_back({p, std::vector<uint8_t>(p.data, p.data + p.size)});
  waiting_bytes_ += sizeof(Waiting) + p.size;
  if (!decoder_->calibrated() && (waiting_.size() > opt_.calibration_wait_packets ||
                                  waiting_bytes_ > opt_.calibration_wait_bytes)) {
    counts_["calibration_wait_limit"] = 1;
    decoder_->use_default_calibration();
  }
}

void Reader::replay_one() {
  on_calibrated();
  Waiting w = std::move(waiting_.front());  // in arrival order
  waiting_.pop_front();
  waiting_bytes_ -= sizeof(Waiting) + w.bytes.size();
  count(decoder_->feed(with_data(w.meta, w.bytes), *frames_));
}

void Reader::on_calibrated() {
  if (frames_) return;  // built once, when the calibration is first known
  AssemblerConfig cfg;
  cfg.sensor = decoder_->model();
  cfg.channels = decoder_->channels();
  cfg.column_step_cdeg = decoder_->column_step_cdeg();
  cfg.split_cdeg = static_cast<int>(std::lround(opt_.split_deg * 100.0)) % 36000;
  cfg.stamp_source = opt_.decoder.time_source;
  cfg.calibration = decoder_->calibration();
  frames_ = decoder_->make_frame_builder(cfg);
  if (!frames_) frames_ = std::make_unique<FrameAssembler>(cfg);
}

void Reader::pull() {
  Packet p;
  if (src_->next(p))
    handle(p);
  else
    end_of_stream();
}

void Reader::end_of_stream() {
  ended_ = true;
  // no calibration packet came: keep the frames anyway (next() replays them)
  if (decoder_ && !decoder_->calibrated() && !waiting_.empty()) decoder_->use_default_calibration();
}

std::optional<Frame> Reader::next() {
  // one step at a time: a waiting packet, a source packet, or the end of the last frame
  while (!(frames_ && frames_->has_frame())) {
    if (decoder_ && decoder_->calibrated() && !waiting_.empty()) {
      replay_one();
    } else if (!ended_) {
      pull();
    } else if (!finished_) {
      finished_ = true;
      if (frames_) frames_->finish();
    } else {
      return std::nullopt;
    }
  }
  Frame f = frames_->pop();
  counts_["points"] += f.valid_points();
  return f;
}

Counters Reader::stats() const {
  Counters c = counts_;
  const SourceStats& s = src_->stats();
  c["records"] = s.records;
  c["non_udp"] = s.non_udp;
  c["malformed"] += s.malformed;
  c["ip_fragments"] = s.fragments;
  c["truncated_records"] = s.truncated_records;
  c["ip_length_mismatch"] = s.ip_length_mismatch;
  c["truncated_file"] = s.truncated_file ? 1 : 0;
  for (const auto& [k, v] : s.counters) c[k] += v;
  c["frames"] = 0;
  if (decoder_)
    for (const auto& [k, v] : decoder_->counters()) c[k] += v;
  if (frames_)
    for (const auto& [k, v] : frames_->counters()) c[k] += v;
  if (const UdpCounters* u = udp_counters(*src_)) {
    c["udp_rejected_source"] = u->rejected_source;
    c["udp_queue_overflow"] = u->queue_overflow;
    c["udp_kernel_drops"] = u->kernel_drops;
    c["udp_oversize"] = u->oversize;
  }
  if (decoder_) {
    const int per = decoder_->firings_per_packet();
    c["dropped"] = (c["gap_firings"] + per / 2) / per;  // missing packets, from azimuth gaps
  }
  return c;
}

namespace {
bool regular_file(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode);
}

bool pcap_magic(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  uint8_t m[4] = {0, 0, 0, 0};
  in.read(reinterpret_cast<char*>(m), 4);
  const uint32_t le = m[0] | (m[1] << 8) | (m[2] << 16) | (uint32_t{m[3]} << 24);
  return le == 0xA1B2C3D4 || le == 0xD4C3B2A1 || le == 0xA1B23C4D || le == 0x4D3CB2A1 ||
         le == 0x0A0D0D0A;  // classic (us, ns, both byte orders) and pcapng
}
}  // namespace

DecoderOptions with_udp_ports(DecoderOptions d, const UdpEndpoint& ep, const std::string& uri) {
  if (d.data_port > 0 && d.data_port != ep.data_port)
    throw Error(uri + " receives data on port " + std::to_string(ep.data_port) +
                " but data_port is " + std::to_string(d.data_port) +
                ": the URI's port is the data port (leave data_port out, or make them equal)");
  if (d.data_port == 0) d.data_port = ep.data_port;
  if (d.info_port == 0 && ep.info_port > 0) d.info_port = ep.info_port;
  return d;
}

std::unique_ptr<Reader> open_reader(const std::string& uri, const ReaderOptions& opt) {
  check_reader_options(opt);
  if (uri.rfind("udp://", 0) == 0) {
    ReaderOptions o = opt;
    if (o.udp.info_port == 0 && o.decoder.info_port > 0) o.udp.info_port = o.decoder.info_port;
    o.decoder = with_udp_ports(o.decoder, parse_udp_uri(uri, o.udp), uri);
    return std::make_unique<Reader>(open_udp(uri, o.udp), o);
  }
  const bool seekable = regular_file(uri);
  if (seekable && opt.decoder.metadata.empty() &&
      (opt.sensor == "auto" || opt.sensor == "ouster")) {
    ReaderOptions o = opt;  // Ouster metadata beside the capture, as ouster-sdk finds it
    o.decoder.metadata = ouster_metadata_beside(uri);
    if (!o.decoder.metadata.empty()) return open_reader(uri, o);
  }
  if (seekable && !pcap_magic(uri) && !opt.decoder.metadata.empty() && opt.raw_payload_bytes == 0)
    return std::make_unique<Reader>(  // Ouster lidar packets back to back: the metadata's size
        open_raw_payloads(uri, ouster::read_metadata(opt.decoder.metadata).packet_bytes()), opt);
  // a pipe, FIFO or /dev/stdin cannot be sniffed and then read again from its start: it is read
  // as pcap / pcapng (what tcpdump -w - writes), or as raw payloads of a given size
  if (opt.raw_payload_bytes > 0 ? !seekable || !pcap_magic(uri)
                                : seekable && !pcap_magic(uri) && looks_like_raw_payloads(uri))
    return std::make_unique<Reader>(open_raw_payloads(uri, opt.raw_payload_bytes), opt);
  return std::make_unique<Reader>(open_pcap(uri, opt.pcap), opt);  // libpcap says what is wrong
}

}  // namespace lidarnn
