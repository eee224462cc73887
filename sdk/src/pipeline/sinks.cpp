// SPDX-License-Identifier: Apache-2.0
#include <arpa/inet.h>
#include <netdb.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

#include "hmdtrack/error.hpp"
#include "hmdtrack/live_tracker.hpp"

namespace hmdtrack {

// ---- CSV ----------------------------------------------------------------------------------------

CsvSink::CsvSink(const std::filesystem::path& path) : file_(std::fopen(path.c_str(), "w")) {
  if (file_ == nullptr) throw Error(path.string() + ": cannot write (" + std::strerror(errno) + ")");
}

CsvSink::~CsvSink() {
  if (file_ != nullptr) std::fclose(file_);
}

void CsvSink::write(const LiveResult& r) {
  if (!header_) {
    std::fputs("#timestamp [ns]", file_);
    for (int i = 0; i < r.z_dim; ++i) std::fprintf(file_, ",z%d", i);
    std::fputc('\n', file_);
    header_ = true;
  }
  std::fprintf(file_, "%lld", static_cast<long long>(r.timestamp));
  for (int i = 0; i < r.z_dim; ++i) std::fprintf(file_, ",%.9g", static_cast<double>(r.z[i]));
  std::fputc('\n', file_);
}

// ---- OSC 1.0 over UDP -----------------------------------------------------------------------------
// A message is its address pattern, its type tag string (both NUL-terminated and padded to a multiple
// of 4 bytes), then its arguments big-endian: int32 'i', float32 'f', int64 'h'.

namespace {

std::size_t padded(std::size_t n) { return (n + 4) & ~static_cast<std::size_t>(3); }  // with its NUL

std::uint8_t* put_string(std::uint8_t* p, const char* s, std::size_t n) {
  std::memcpy(p, s, n);
  std::memset(p + n, 0, padded(n) - n);
  return p + padded(n);
}

std::uint8_t* put_u32(std::uint8_t* p, std::uint32_t v) {
  v = htonl(v);
  std::memcpy(p, &v, 4);
  return p + 4;
}

std::uint8_t* put_i64(std::uint8_t* p, std::int64_t v) {
  const auto u = static_cast<std::uint64_t>(v);
  p = put_u32(p, static_cast<std::uint32_t>(u >> 32));
  return put_u32(p, static_cast<std::uint32_t>(u & 0xffffffffu));
}

std::uint8_t* put_f32(std::uint8_t* p, float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, 4);
  return put_u32(p, u);
}

}  // namespace

OscSender::OscSender(const std::string& host, int port, std::string prefix) : prefix_(std::move(prefix)) {
  if (port <= 0 || port > 65535) throw Error("OSC: port " + std::to_string(port) + " is not within 1..65535");
  if (prefix_.empty() || prefix_[0] != '/') throw Error("OSC: the address prefix must start with '/', got '" + prefix_ + "'");
  addrinfo hints{};
  hints.ai_family = AF_INET;
  hints.ai_socktype = SOCK_DGRAM;
  addrinfo* found = nullptr;
  const int rc = getaddrinfo(host.c_str(), std::to_string(port).c_str(), &hints, &found);
  if (rc != 0 || found == nullptr) throw Error("OSC: cannot resolve host '" + host + "' (" + gai_strerror(rc) + ")");
  static_assert(sizeof(sockaddr_in) <= sizeof(address_), "sockaddr_in must fit");
  std::memcpy(address_.data(), found->ai_addr, sizeof(sockaddr_in));
  freeaddrinfo(found);
  socket_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (socket_ < 0) throw Error(std::string("OSC: cannot open a UDP socket (") + std::strerror(errno) + ")");
  // The largest message: PREFIX/z with ",h" + 512 'f' tags, an int64 and 512 floats.
  buffer_.resize(padded(prefix_.size() + 8) + padded(2 + LiveResult::kMaxCode) + 8 + 4 * LiveResult::kMaxCode);
}

OscSender::~OscSender() {
  if (socket_ >= 0) ::close(socket_);
}

void OscSender::write(const LiveResult& r) {
  auto send = [&](std::uint8_t* end) {
    const auto n = static_cast<std::size_t>(end - buffer_.data());
    const ssize_t sent = ::sendto(socket_, buffer_.data(), n, 0, reinterpret_cast<const sockaddr*>(address_.data()),
                                  sizeof(sockaddr_in));
    if (sent == static_cast<ssize_t>(n)) {
      ++sent_;
    } else {
      ++dropped_;  // the socket buffer is full or the network refused: a later datagram carries newer z
    }
  };
  // PREFIX/z ,h f...f
  char address[160];
  const int na = std::snprintf(address, sizeof(address), "%s/z", prefix_.c_str());
  std::uint8_t* p = put_string(buffer_.data(), address, static_cast<std::size_t>(na));
  char tags[2 + LiveResult::kMaxCode + 1];
  tags[0] = ',';
  tags[1] = 'h';
  std::memset(tags + 2, 'f', static_cast<std::size_t>(r.z_dim));
  p = put_string(p, tags, static_cast<std::size_t>(2 + r.z_dim));
  p = put_i64(p, r.timestamp);
  for (int i = 0; i < r.z_dim; ++i) p = put_f32(p, r.z[i]);
  send(p);
  // PREFIX/status ,hfif: timestamp, confidence, is_valid, latency in ms
  const int ns = std::snprintf(address, sizeof(address), "%s/status", prefix_.c_str());
  p = put_string(buffer_.data(), address, static_cast<std::size_t>(ns));
  p = put_string(p, ",hfif", 5);
  p = put_i64(p, r.timestamp);
  p = put_f32(p, r.confidence);
  p = put_u32(p, r.is_valid ? 1u : 0u);
  p = put_f32(p, static_cast<float>(static_cast<double>(r.latency_ns) * 1e-6));
  send(p);
}

}  // namespace hmdtrack
