#include "lidarnn/source/udp_source.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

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

constexpr size_t kMaxPayload = 2048;  // every sensor payload here is <= 1248 bytes

int64_t now_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch()).count();
}

uint32_t parse_ipv4(const std::string& host, const std::string& what) {
  in_addr a{};
  if (inet_pton(AF_INET, host.c_str(), &a) != 1)
    throw Error(what + ": '" + host + "' is not an IPv4 address");
  return ntohl(a.s_addr);
}

int bind_udp(uint32_t host, int port, int rcvbuf, const std::string& uri) {
  const int fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) throw Error(uri + ": socket: " + std::strerror(errno));
  const int one = 1;
  setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
  setsockopt(fd, SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one);  // kernel drop counter per datagram
  sockaddr_in sa{};
  sa.sin_family = AF_INET;
  sa.sin_port = htons(static_cast<uint16_t>(port));
  sa.sin_addr.s_addr = htonl(host);
  if (bind(fd, reinterpret_cast<sockaddr*>(&sa), sizeof sa) != 0) {
    const std::string e = std::strerror(errno);
    close(fd);
    throw Error(uri + ": cannot bind UDP port " + std::to_string(port) + ": " + e);
  }
  return fd;
}

struct Datagram {
  std::vector<uint8_t> bytes;
  int64_t capture_ns = 0;
  uint32_t src_ip = 0;
  uint16_t src_port = 0, dst_port = 0;
};

class UdpSource final : public PacketSource {
 public:
  UdpSource(std::string uri, uint32_t host, int data_port, int info_port, const UdpOptions& opt)
      : uri_(std::move(uri)), opt_(opt) {
    ports_.push_back(data_port);
    fds_.push_back(bind_udp(host, data_port, opt.receive_buffer_bytes, uri_));
    if (info_port > 0 && info_port != data_port) {
      try {
        fds_.push_back(bind_udp(host, info_port, opt.receive_buffer_bytes, uri_));
        ports_.push_back(info_port);
      } catch (...) {
        close(fds_[0]);
        throw;
      }
    }
    if (!opt.sensor_address.empty()) sensor_ip_ = parse_ipv4(opt.sensor_address, uri_);
    last_packet_ = std::chrono::steady_clock::now();
    thread_ = std::thread([this] { receive_loop(); });
  }

  ~UdpSource() override {
    stop_ = true;
    thread_.join();
    for (int fd : fds_) close(fd);
  }

  bool next(Packet& out) override {
    std::unique_lock<std::mutex> lock(mu_);
    while (queue_.empty()) {
      if (opt_.interrupted && opt_.interrupted()) return false;
      if (opt_.timeout_s > 0 && std::chrono::steady_clock::now() - last_packet_ >
                                    std::chrono::duration<double>(opt_.timeout_s))
        return false;
      cv_.wait_for(lock, std::chrono::milliseconds(100));
    }
    cur_ = std::move(queue_.front());
    queue_.pop_front();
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

  const SourceStats& stats() const override {
    std::lock_guard<std::mutex> lock(mu_);
    snapshot_ = stats_;
    return snapshot_;
  }
  std::string describe() const override {
    std::string p;
    for (int port : ports_) p += (p.empty() ? "" : ", ") + std::to_string(port);
    return "live UDP " + uri_ + " (ports " + p + ")";
  }
  const UdpCounters& counters() const {
    std::lock_guard<std::mutex> lock(mu_);
    counters_snapshot_ = counters_;
    return counters_snapshot_;
  }

 private:
  void receive_loop() {
    std::vector<pollfd> pfd;
    for (int fd : fds_) pfd.push_back({fd, POLLIN, 0});
    uint8_t buf[kMaxPayload + 1];
    alignas(cmsghdr) char control[CMSG_SPACE(sizeof(uint32_t))];
    uint32_t kernel_drops_seen = 0;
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
        const int64_t t = now_ns();
        for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c; c = CMSG_NXTHDR(&msg, c))
          if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL) {
            uint32_t total = 0;
            std::memcpy(&total, CMSG_DATA(c), sizeof total);
            // a running total per socket; both sockets share one counter only approximately
            if (total > kernel_drops_seen) {
              std::lock_guard<std::mutex> lock(mu_);
              counters_.kernel_drops += total - kernel_drops_seen;
              kernel_drops_seen = total;
            }
          }
        const uint32_t src = ntohl(from.sin_addr.s_addr);
        std::lock_guard<std::mutex> lock(mu_);
        ++stats_.records;
        last_packet_ = std::chrono::steady_clock::now();
        if (sensor_ip_ && src != sensor_ip_) {
          ++counters_.rejected_source;  // another host on our port: never decoded
          continue;
        }
        if (static_cast<size_t>(n) > kMaxPayload) {
          ++counters_.oversize;
          ++stats_.malformed;
          continue;
        }
        if (queue_.size() >= opt_.queue_packets) {
          ++counters_.queue_overflow;
          continue;
        }
        Datagram d;
        d.bytes.assign(buf, buf + n);
        d.capture_ns = t;
        d.src_ip = src;
        d.src_port = ntohs(from.sin_port);
        d.dst_port = static_cast<uint16_t>(ports_[i]);
        queue_.push_back(std::move(d));
        cv_.notify_one();
      }
    }
  }

  std::string uri_;
  UdpOptions opt_;
  std::vector<int> fds_, ports_;
  uint32_t sensor_ip_ = 0;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Datagram> queue_;
  Datagram cur_;
  std::chrono::steady_clock::time_point last_packet_;
  SourceStats stats_;
  UdpCounters counters_;
  mutable SourceStats snapshot_;
  mutable UdpCounters counters_snapshot_;
};

}  // namespace

std::unique_ptr<PacketSource> open_udp(const std::string& uri, const UdpOptions& opt) {
  const std::string rest = uri.substr(6);  // after "udp://"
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
  int info = opt.info_port;
  if (info == 0) info = port == 6699 ? 7788 : port == 2368 ? 8308 : 0;
  return std::make_unique<UdpSource>(uri, parse_ipv4(host.empty() ? "0.0.0.0" : host, uri), port,
                                     info, opt);
}

const UdpCounters* udp_counters(const PacketSource& src) {
  const auto* u = dynamic_cast<const UdpSource*>(&src);
  return u ? &u->counters() : nullptr;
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
      const auto due = t0 + std::chrono::nanoseconds(
                                static_cast<int64_t>((p.capture_ns - first_ns) / opt.rate));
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
