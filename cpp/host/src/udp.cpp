#include "lqtrack/udp.hpp"

#include <arpa/inet.h>
#include <poll.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

namespace lqtrack {

bool UdpEndpoint::loopback() const { return (ntohl(addr.sin_addr.s_addr) >> 24) == 127; }

Status parse_udp_url(const char* flag, const char* text, bool allow_remote, bool port_zero_ok,
                     UdpEndpoint& ep, Error& err) {
  const auto bad = [&](const char* why) {
    return err.set(Status::kUsage, "%s '%.80s': %s", flag, text, why);
  };
  if (std::strncmp(text, "udp://", 6) != 0) return bad("expected udp://HOST:PORT");
  const std::string rest(text + 6);
  const std::size_t colon = rest.rfind(':');
  if (colon == std::string::npos || colon == 0) return bad("expected udp://HOST:PORT");
  std::string host = rest.substr(0, colon);
  const std::string port = rest.substr(colon + 1);
  if (port.empty() || port.size() > 5 || port.find_first_not_of("0123456789") != std::string::npos) {
    return bad("the port must be a number 1..65535");
  }
  const long p = std::strtol(port.c_str(), nullptr, 10);
  if (p > 65535 || (p == 0 && !port_zero_ok)) return bad("the port must be a number 1..65535");
  if (host == "localhost") host = "127.0.0.1";
  UdpEndpoint e;
  e.addr.sin_family = AF_INET;
  e.addr.sin_port = htons(static_cast<std::uint16_t>(p));
  if (inet_pton(AF_INET, host.c_str(), &e.addr.sin_addr) != 1) {
    return bad("the host must be a dotted IPv4 address or localhost");
  }
  if (!e.loopback() && !allow_remote) {
    return bad("not a loopback address; the link has no authentication: pass --allow-remote to use another network");
  }
  ep = e;
  return Status::kOk;
}

bool same_endpoint(const sockaddr_in& a, const sockaddr_in& b) {
  return a.sin_family == b.sin_family && a.sin_port == b.sin_port && a.sin_addr.s_addr == b.sin_addr.s_addr;
}

void format_endpoint(const sockaddr_in& a, char* buf, std::size_t size) {
  char host[INET_ADDRSTRLEN] = "?";
  inet_ntop(AF_INET, &a.sin_addr, host, sizeof host);
  std::snprintf(buf, size, "%s:%u", host, static_cast<unsigned>(ntohs(a.sin_port)));
}

UdpSocket::~UdpSocket() { close(); }

void UdpSocket::close() {
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
}

namespace {

int open_socket(Error& err) {
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) err.set(Status::kUsage, "cannot open a UDP socket: %s", std::strerror(errno));
  return fd;
}

}  // namespace

Status UdpSocket::bind(const UdpEndpoint& local, Error& err) {
  close();
  if ((fd_ = open_socket(err)) < 0) return err.status;
  if (::bind(fd_, reinterpret_cast<const sockaddr*>(&local.addr), sizeof local.addr) != 0) {
    char where[64];
    format_endpoint(local.addr, where, sizeof where);
    const int e = errno;
    close();
    return err.set(Status::kUsage, "cannot listen on udp://%s: %s", where, std::strerror(e));
  }
  return Status::kOk;
}

Status UdpSocket::connect(const UdpEndpoint& remote, Error& err) {
  close();
  if ((fd_ = open_socket(err)) < 0) return err.status;
  UdpEndpoint local;
  local.addr.sin_family = AF_INET;
  local.addr.sin_addr.s_addr = remote.loopback() ? htonl(INADDR_LOOPBACK) : htonl(INADDR_ANY);
  char where[64];
  format_endpoint(remote.addr, where, sizeof where);
  if (::bind(fd_, reinterpret_cast<const sockaddr*>(&local.addr), sizeof local.addr) != 0 ||
      ::connect(fd_, reinterpret_cast<const sockaddr*>(&remote.addr), sizeof remote.addr) != 0) {
    const int e = errno;
    close();
    return err.set(Status::kUsage, "cannot open the link to udp://%s: %s", where, std::strerror(e));
  }
  return Status::kOk;
}

bool UdpSocket::send(const std::uint8_t* data, std::size_t size) {
  return ::send(fd_, data, size, 0) == static_cast<ssize_t>(size);
}

bool UdpSocket::send_to(const std::uint8_t* data, std::size_t size, const sockaddr_in& to) {
  return ::sendto(fd_, data, size, 0, reinterpret_cast<const sockaddr*>(&to), sizeof to) ==
         static_cast<ssize_t>(size);
}

long UdpSocket::receive(std::uint8_t* data, std::size_t capacity, std::int64_t timeout_ns, sockaddr_in* from) {
  const std::int64_t deadline = monotonic_ns() + timeout_ns;
  for (;;) {
    const std::int64_t left = deadline - monotonic_ns();
    pollfd pfd{fd_, POLLIN, 0};
    const int ms = left <= 0 ? 0 : static_cast<int>((left + 999999) / 1000000);
    const int r = ::poll(&pfd, 1, ms);
    if (r < 0 && errno == EINTR) {
      if (left <= 0) return kTimedOut;
      continue;
    }
    if (r < 0) return kSocketError;
    if (r == 0) {
      if (monotonic_ns() < deadline) continue;  // poll rounds to ms
      return kTimedOut;
    }
    sockaddr_in src{};
    socklen_t len = sizeof src;
    // MSG_TRUNC: the datagram's real length, so an oversized one is seen as such.
    const ssize_t n = ::recvfrom(fd_, data, capacity, MSG_TRUNC, reinterpret_cast<sockaddr*>(&src), &len);
    if (n < 0) {
      if (errno == EINTR || errno == EAGAIN) continue;
      return kSocketError;  // e.g. ECONNREFUSED: nobody listens at the peer's port (ICMP)
    }
    if (from != nullptr) *from = src;
    return static_cast<std::size_t>(n) > capacity ? static_cast<long>(capacity) + 1 : static_cast<long>(n);
  }
}

sockaddr_in UdpSocket::local_address() const {
  sockaddr_in a{};
  socklen_t len = sizeof a;
  ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len);
  return a;
}

std::int64_t monotonic_ns() {
  timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return static_cast<std::int64_t>(t.tv_sec) * 1000000000LL + t.tv_nsec;
}

}  // namespace lqtrack
