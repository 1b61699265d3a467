#include "lidarnn/source/udp_source.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <mutex>
#include <thread>
#include <vector>

#include "lidarnn/error.hpp"

namespace lidarnn {

namespace {

int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

uint32_t parse_ipv4(const std::string& host, const std::string& what) {
  in_addr a{};
  if (inet_pton(AF_INET, host.c_str(), &a) != 1)
    throw Error(what + ": '" + host + "' is not an IPv4 address");
  return ntohl(a.s_addr);
}

std::string ipv4_text(uint32_t ip) {
  in_addr a{};
  a.s_addr = htonl(ip);
  char buf[INET_ADDRSTRLEN] = {};
  inet_ntop(AF_INET, &a, buf, sizeof buf);
  return buf;
}

// Addresses no datagram comes from: a filter on one would silently match nothing.
void check_sensor_address(uint32_t ip, const std::string& text) {
  const bool any = ip == 0, broadcast = ip == 0xFFFFFFFFu, multicast = (ip >> 28) == 0xE;
  if (any || broadcast || multicast)
    throw Error("sensor_address " + text + " is " +
                (any         ? "the 'any' address (it means any only in udp://0.0.0.0:PORT)"
                 : broadcast ? "the broadcast address"
                             : "a multicast group") +
                ", never a sender: give the sensor's own IPv4 address, or leave sensor_address "
                "out to accept every sender");
}

int bind_udp(uint32_t host, int port, int rcvbuf, const std::string& uri) {
  const int fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) throw Error(uri + ": socket: " + std::strerror(errno));
  // No SO_REUSEADDR: with it a second receiver binds the same port and takes the traffic.
  const int one = 1;
  setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
  setsockopt(fd, SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one);  // kernel drop counter per datagram
  sockaddr_in sa{};
  sa.sin_family = AF_INET;
  sa.sin_port = htons(static_cast<uint16_t>(port));
  sa.sin_addr.s_addr = htonl(host);
  if (bind(fd, reinterpret_cast<sockaddr*>(&sa), sizeof sa) != 0) {
    const int err = errno;
    close(fd);
    const std::string where = "UDP port " + std::to_string(port) + " on " + ipv4_text(host);
    if (err == EADDRINUSE)
      throw Error(uri + ": " + where +
                  " is in use: another program (or another lidarnn) is "
                  "receiving on it; stop it, or listen on another port");
    throw Error(uri + ": cannot bind " + where + ": " + std::strerror(err));
  }
  return fd;
}

struct Datagram {
  std::vector<uint8_t> bytes;
  int64_t capture_ns = 0;
  uint32_t src_ip = 0;
  uint16_t src_port = 0, dst_port = 0;
};

size_t entry_bytes(const Datagram& d) { return d.bytes.capacity() + kUdpEntryOverheadBytes; }

// Datagrams per (sender, port), for saying what arrived; a few senders, the rest summed.
class SenderTable {
 public:
  void count(uint32_t ip, uint16_t port) {
    for (Entry& e : entries_)
      if (e.ip == ip && e.port == port) {
        ++e.datagrams;
        return;
      }
    if (entries_.size() < kMax)
      entries_.push_back({ip, port, 1});
    else
      ++others_;
  }
  /// e.g. "222 UDP datagrams on port 7000 from 10.0.0.5" ("" before the first).
  std::string text(int64_t total) const {
    if (entries_.empty() && others_ == 0) return "";
    std::vector<Entry> e = entries_;
    std::stable_sort(e.begin(), e.end(),
                     [](const Entry& a, const Entry& b) { return a.datagrams > b.datagrams; });
    std::string s = std::to_string(total) + (total == 1 ? " UDP datagram" : " UDP datagrams");
    if (e.size() == 1 && others_ == 0) return s + on(e[0]);
    s += ":";
    for (size_t i = 0; i < e.size(); ++i)
      s += (i ? ", " : " ") + std::to_string(e[i].datagrams) + on(e[i]);
    if (others_) s += ", " + std::to_string(others_) + " from further senders";
    return s;
  }

 private:
  struct Entry {
    uint32_t ip;
    uint16_t port;
    int64_t datagrams;
  };
  static std::string on(const Entry& e) {
    return " on port " + std::to_string(e.port) + " from " + ipv4_text(e.ip);
  }
  static constexpr size_t kMax = 8;
  std::vector<Entry> entries_;
  int64_t others_ = 0;
};

class Intake : public UdpIntake {
 public:
  Intake(std::string uri, const UdpEndpoint& ep, const UdpOptions& opt)
      : uri_(std::move(uri)), ep_(ep), opt_(opt) {
    if (!opt.sensor_address.empty()) {
      sensor_ip_ = parse_ipv4(opt.sensor_address, uri_ + ": sensor_address");
      check_sensor_address(sensor_ip_, opt.sensor_address);
      filter_source_ = true;
    }
    if (opt.queue_packets < 1) throw Error(uri_ + ": queue_packets must be at least 1");
    const size_t least = kUdpMaxPayloadBytes + kUdpEntryOverheadBytes;
    if (opt.queue_bytes < least)
      throw Error(uri_ + ": queue_bytes " + std::to_string(opt.queue_bytes) +
                  " holds no datagram: at least " + std::to_string(least));
    last_accepted_ = std::chrono::steady_clock::now();
  }

  bool next(Packet& out) override {
    std::unique_lock<std::mutex> lock(mu_);
    while (queue_.empty()) {
      if (finished_) return false;
      if (opt_.interrupted && opt_.interrupted()) return false;
      if (opt_.timeout_s > 0 && std::chrono::steady_clock::now() - last_accepted_ >
                                    std::chrono::duration<double>(opt_.timeout_s))
        return false;
      cv_.wait_for(lock, std::chrono::milliseconds(100));
    }
    cur_ = std::move(queue_.front());
    queue_.pop_front();
    queued_bytes_ -= entry_bytes(cur_);
    ++stats_.udp_packets;
    out = Packet{};
    out.data = cur_.bytes.data();
    out.size = cur_.bytes.size();
    out.src_ip = cur_.src_ip;
    out.src_port = cur_.src_port;
    out.dst_port = cur_.dst_port;
    out.capture_ns = cur_.capture_ns;
    out.position = stats_.udp_packets;
    return true;
  }

  void receive(const UdpDatagram& in) override {
    std::lock_guard<std::mutex> lock(mu_);
    ++stats_.records;
    senders_.count(in.src_ip, in.dst_port);
    if (filter_source_ && in.src_ip != sensor_ip_) {
      ++counters_.rejected_source;  // another host on our port: never decoded
      return;
    }
    if (in.size > kUdpMaxPayloadBytes) {
      ++counters_.oversize;
      ++stats_.malformed;
      return;
    }
    last_accepted_ = std::chrono::steady_clock::now();  // the sensor is alive, queued or not
    const size_t cost = in.size + kUdpEntryOverheadBytes;
    if (queue_.size() >= opt_.queue_packets || queued_bytes_ + cost > opt_.queue_bytes) {
      ++counters_.queue_overflow;
      return;
    }
    Datagram d;
    d.bytes.assign(in.data, in.data + in.size);
    d.capture_ns = in.capture_ns;
    d.src_ip = in.src_ip;
    d.src_port = in.src_port;
    d.dst_port = in.dst_port;
    queued_bytes_ += entry_bytes(d);
    counters_.queue_peak_bytes =
        std::max(counters_.queue_peak_bytes, static_cast<int64_t>(queued_bytes_));
    queue_.push_back(std::move(d));
    cv_.notify_one();
  }

  void add_kernel_drops(int64_t n) {
    std::lock_guard<std::mutex> lock(mu_);
    counters_.kernel_drops += n;
  }

  void finish() override {
    std::lock_guard<std::mutex> lock(mu_);
    finished_ = true;
    cv_.notify_one();
  }

  const SourceStats& stats() const override {
    std::lock_guard<std::mutex> lock(mu_);
    snapshot_ = stats_;
    return snapshot_;
  }
  /// The ports, then what arrived so far: "live UDP udp://0.0.0.0:7000 (port 7000); 222 UDP
  /// datagrams on port 7000 from 10.0.0.5".
  std::string describe() const override {
    std::string p = std::to_string(ep_.data_port);
    if (ep_.info_port > 0 && ep_.info_port != ep_.data_port)
      p = "ports " + p + ", " + std::to_string(ep_.info_port);
    else
      p = "port " + p;
    std::lock_guard<std::mutex> lock(mu_);
    const std::string arrived = senders_.text(stats_.records);
    return "live UDP " + uri_ + " (" + p + ")" + (arrived.empty() ? "" : "; " + arrived);
  }
  UdpCounters counters() const override {
    std::lock_guard<std::mutex> lock(mu_);
    return counters_;
  }
  const UdpCounters* counters_snapshot() const {
    std::lock_guard<std::mutex> lock(mu_);
    counters_snapshot_ = counters_;
    return &counters_snapshot_;
  }

 protected:
  const std::string uri_;
  const UdpEndpoint ep_;
  const UdpOptions opt_;

 private:
  uint32_t sensor_ip_ = 0;
  bool filter_source_ = false;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Datagram> queue_;
  size_t queued_bytes_ = 0;
  bool finished_ = false;
  Datagram cur_;
  std::chrono::steady_clock::time_point last_accepted_;
  SourceStats stats_;
  UdpCounters counters_;
  SenderTable senders_;
  mutable SourceStats snapshot_;
  mutable UdpCounters counters_snapshot_;
};

// The intake fed by a receiver thread from the bound sockets.
class UdpSource final : public Intake {
 public:
  UdpSource(std::string uri, const UdpEndpoint& ep, const UdpOptions& opt)
      : Intake(std::move(uri), ep, opt) {
    fds_.push_back(bind_udp(ep.host, ep.data_port, opt.receive_buffer_bytes, uri_));
    ports_.push_back(ep.data_port);
    if (ep.info_port > 0 && ep.info_port != ep.data_port) {
      try {
        fds_.push_back(bind_udp(ep.host, ep.info_port, opt.receive_buffer_bytes, uri_));
        ports_.push_back(ep.info_port);
      } catch (...) {
        close(fds_[0]);
        throw;
      }
    }
    thread_ = std::thread([this] { receive_loop(); });
  }

  ~UdpSource() override {
    stop_ = true;
    thread_.join();
    for (int fd : fds_) close(fd);
  }

 private:
  void receive_loop() {
    std::vector<pollfd> pfd;
    for (int fd : fds_) pfd.push_back({fd, POLLIN, 0});
    std::vector<uint32_t> kernel_drops_seen(fds_.size(), 0);  // SO_RXQ_OVFL: a total per socket
    uint8_t buf[kUdpMaxPayloadBytes + 1];  // one more: a larger datagram shows as oversize
    alignas(cmsghdr) char control[CMSG_SPACE(sizeof(uint32_t))];
    while (!stop_) {
      if (poll(pfd.data(), pfd.size(), 100) <= 0) continue;
      for (size_t i = 0; i < pfd.size(); ++i) {
        if (!(pfd[i].revents & POLLIN)) continue;
        sockaddr_in from{};
        iovec iov{buf, sizeof buf};
        msghdr msg{};
        msg.msg_name = &from;
        msg.msg_namelen = sizeof from;
        msg.msg_iov = &iov;
        msg.msg_iovlen = 1;
        msg.msg_control = control;
        msg.msg_controllen = sizeof control;
        const ssize_t n = recvmsg(fds_[i], &msg, MSG_DONTWAIT);
        if (n < 0) continue;
        for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c; c = CMSG_NXTHDR(&msg, c))
          if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL) {
            uint32_t total = 0;
            std::memcpy(&total, CMSG_DATA(c), sizeof total);
            if (total > kernel_drops_seen[i]) {
              add_kernel_drops(total - kernel_drops_seen[i]);
              kernel_drops_seen[i] = total;
            }
          }
        UdpDatagram d;
        d.data = buf;
        d.size = static_cast<size_t>(n);
        d.src_ip = ntohl(from.sin_addr.s_addr);
        d.src_port = ntohs(from.sin_port);
        d.dst_port = static_cast<uint16_t>(ports_[i]);
        d.capture_ns = now_ns();
        receive(d);
      }
    }
  }

  std::vector<int> fds_, ports_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
};

}  // namespace

UdpEndpoint parse_udp_uri(const std::string& uri, const UdpOptions& opt) {
  if (uri.rfind("udp://", 0) != 0)
    throw Error("'" + uri + "': expected udp://HOST:PORT (e.g. udp://0.0.0.0:6699)");
  const std::string rest = uri.substr(6);
  const size_t colon = rest.rfind(':');
  if (colon == std::string::npos)
    throw Error("'" + uri + "': expected udp://HOST:PORT (e.g. udp://0.0.0.0:6699)");
  const std::string host = rest.substr(0, colon);
  int port = 0;
  try {
    size_t used = 0;
    port = std::stoi(rest.substr(colon + 1), &used);
    if (used != rest.size() - colon - 1) port = -1;
  } catch (...) {
    port = -1;
  }
  if (port <= 0 || port > 65535) throw Error("'" + uri + "': bad port");
  UdpEndpoint ep;
  ep.host = parse_ipv4(host.empty() ? "0.0.0.0" : host, uri);
  ep.data_port = port;
  ep.info_port = opt.info_port;
  if (ep.info_port == 0)
    ep.info_port = port == 6699 ? 7788 : port == 2368 ? 8308 : port == 7502 ? 7503 : 0;
  if (ep.info_port < 0 || ep.info_port > 65535)
    throw Error("'" + uri + "': bad info port " + std::to_string(ep.info_port));
  return ep;
}

std::unique_ptr<UdpIntake> make_udp_intake(const std::string& uri, const UdpOptions& opt) {
  return std::make_unique<Intake>(uri, parse_udp_uri(uri, opt), opt);
}

std::unique_ptr<PacketSource> open_udp(const std::string& uri, const UdpOptions& opt) {
  return std::make_unique<UdpSource>(uri, parse_udp_uri(uri, opt), opt);
}

const UdpCounters* udp_counters(const PacketSource& src) {
  const auto* u = dynamic_cast<const Intake*>(&src);
  return u ? u->counters_snapshot() : nullptr;
}

ReplayResult replay_udp(const std::string& capture_path, const ReplayOptions& opt) {
  auto src = open_pcap(capture_path);
  const int fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) throw Error(std::string("replay: socket: ") + std::strerror(errno));
  struct Closer {
    int fd;
    ~Closer() { close(fd); }
  } closer{fd};
  if (!opt.source_host.empty()) {
    sockaddr_in sa{};
    sa.sin_family = AF_INET;
    sa.sin_addr.s_addr = htonl(parse_ipv4(opt.source_host, "replay source"));
    if (bind(fd, reinterpret_cast<sockaddr*>(&sa), sizeof sa) != 0)
      throw Error("replay: cannot bind " + opt.source_host + ": " + std::strerror(errno));
  }
  const uint32_t dest = parse_ipv4(opt.dest_host, "replay destination");
  ReplayResult r;
  const auto t0 = std::chrono::steady_clock::now();
  int64_t first_ns = 0;
  Packet p;
  while (src->next(p)) {
    if (r.sent == 0) first_ns = p.capture_ns;
    if (opt.rate > 0) {
      const auto due =
          t0 + std::chrono::nanoseconds(static_cast<int64_t>((p.capture_ns - first_ns) / opt.rate));
      std::this_thread::sleep_until(due);
    }
    sockaddr_in to{};
    to.sin_family = AF_INET;
    to.sin_port = htons(static_cast<uint16_t>(p.dst_port + opt.port_offset));
    to.sin_addr.s_addr = htonl(dest);
    if (sendto(fd, p.data, p.size, 0, reinterpret_cast<sockaddr*>(&to), sizeof to) < 0)
      throw Error(std::string("replay: sendto: ") + std::strerror(errno));
    ++r.sent;
  }
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

}  // namespace lidarnn
