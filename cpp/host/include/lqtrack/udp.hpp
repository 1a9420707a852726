// UDP on IPv4 for the I/O link (docs/io-protocol.md): the udp://HOST:PORT endpoints of
// `lqtrack-controller --io` and `lqtrack-plant --listen`, and a socket with a receive timeout.
// HOST is a dotted IPv4 address or `localhost`; no name lookup happens.
#pragma once

#include <netinet/in.h>

#include <cstddef>
#include <cstdint>

#include "lqtrack/status.hpp"

namespace lqtrack {

struct UdpEndpoint {
  sockaddr_in addr{};
  bool loopback() const;  // 127.0.0.0/8
};

// Parses `udp://HOST:PORT` given to flag (for the message). A non-loopback host is refused
// unless allow_remote: the link carries actuator commands and has no authentication.
Status parse_udp_url(const char* flag, const char* text, bool allow_remote, bool port_zero_ok,
                     UdpEndpoint& ep, Error& err);
bool same_endpoint(const sockaddr_in& a, const sockaddr_in& b);
void format_endpoint(const sockaddr_in& a, char* buf, std::size_t size);  // "127.0.0.1:4000"

class UdpSocket {
 public:
  UdpSocket() = default;
  UdpSocket(const UdpSocket&) = delete;
  UdpSocket& operator=(const UdpSocket&) = delete;
  ~UdpSocket();

  Status bind(const UdpEndpoint& local, Error& err);  // a plant's --listen
  // A controller's socket: bound to the loopback (or any, for a remote plant) on an ephemeral
  // port, and connected to the plant, so the kernel drops datagrams from any other sender.
  Status connect(const UdpEndpoint& remote, Error& err);
  bool send(const std::uint8_t* data, std::size_t size);                        // to the connected peer
  bool send_to(const std::uint8_t* data, std::size_t size, const sockaddr_in& to);
  // One datagram within timeout_ns (0: only what is queued). Returns its length, >= 0 (a longer
  // one is cut to capacity and reported as capacity + 1), kTimedOut or kSocketError.
  static constexpr long kTimedOut = -1, kSocketError = -2;
  long receive(std::uint8_t* data, std::size_t capacity, std::int64_t timeout_ns, sockaddr_in* from);
  sockaddr_in local_address() const;
  void close();

 private:
  int fd_ = -1;
};

std::int64_t monotonic_ns();

}  // namespace lqtrack
