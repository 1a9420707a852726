// The I/O link's frame codec (core io_frame, docs/io-protocol.md) for plant processes written in
// Python: the same encoder and the same structural checks (length, magic, version, counts, CRC,
// kind and flags, session, finiteness) as lqtrack-plant's, and its udp://HOST:PORT rule.
#include <arpa/inet.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <vector>

#include "lqtrack/io_frame.hpp"
#include "lqtrack/udp.hpp"

namespace py = pybind11;

namespace lqtrack::bindings {

namespace {

void fill(const std::vector<double>& from, double* to, int& count, const char* what) {
  if (from.size() > static_cast<std::size_t>(kMaxChannels)) {
    throw py::value_error(std::string("encode_frame: ") + what + ": at most " +
                          std::to_string(kMaxChannels) + " values");
  }
  count = static_cast<int>(from.size());
  for (std::size_t i = 0; i < from.size(); ++i) to[i] = from[i];
}

}  // namespace

void bind_io_frame(py::module_& m) {
  m.attr("FRAME_OUTPUTS") = static_cast<int>(FrameKind::kOutputs);
  m.attr("FRAME_INPUTS") = static_cast<int>(FrameKind::kInputs);
  m.attr("FRAME_END") = static_cast<int>(FrameKind::kEnd);
  m.attr("FRAME_FRESH") = static_cast<int>(kFrameFresh);
  m.attr("FRAME_MAX_BYTES") = static_cast<int>(kMaxFrameBytes);
  m.def(
      "encode_frame",
      [](int kind, int flags, std::uint32_t session, std::uint64_t seq, std::int64_t tick,
         double period, double t0, const std::vector<double>& values, const std::vector<double>& truth) {
        if (kind < 1 || kind > 3 || flags < 0 || flags > 255) {
          throw py::value_error("encode_frame: kind is 1, 2 or 3 and flags a byte");
        }
        Frame f;
        f.kind = static_cast<FrameKind>(kind);
        f.flags = static_cast<std::uint8_t>(flags);
        f.session = session;
        f.seq = seq;
        f.tick = tick;
        f.period = period;
        f.t0 = t0;
        fill(values, f.value, f.values, "values");
        fill(truth, f.true_value, f.truth, "truth");
        std::uint8_t buf[kMaxFrameBytes];
        const std::size_t n = encode_frame(f, buf);
        return py::bytes(reinterpret_cast<const char*>(buf), n);
      },
      py::arg("kind"), py::arg("flags"), py::arg("session"), py::arg("seq"), py::arg("tick"),
      py::arg("period"), py::arg("t0"), py::arg("values"), py::arg("truth") = std::vector<double>{},
      "One datagram of the I/O link (the C++ encode_frame).");
  m.def(
      "decode_frame",
      [](const py::bytes& data) -> py::tuple {
        const std::string s = data;
        Frame f;
        const FrameError e = decode_frame(reinterpret_cast<const std::uint8_t*>(s.data()), s.size(), f);
        if (e != FrameError::kOk) return py::make_tuple(frame_error_name(e), py::none());
        py::dict d;
        d["kind"] = static_cast<int>(f.kind);
        d["flags"] = static_cast<int>(f.flags);
        d["session"] = f.session;
        d["seq"] = f.seq;
        d["tick"] = f.tick;
        d["period"] = f.period;
        d["t0"] = f.t0;
        d["values"] = std::vector<double>(f.value, f.value + f.values);
        d["truth"] = std::vector<double>(f.true_value, f.true_value + f.truth);
        return py::make_tuple("ok", d);
      },
      py::arg("data"),
      "(error, frame): the C++ decode_frame's checks; error is 'ok' and frame a dict (kind, flags, "
      "session, seq, tick, period, t0, values, truth), or the check that failed and None.");
  m.def(
      "parse_udp_url",
      [](const std::string& flag, const std::string& text, bool allow_remote, bool port_zero_ok) {
        UdpEndpoint ep;
        Error err;
        if (parse_udp_url(flag.c_str(), text.c_str(), allow_remote, port_zero_ok, ep, err) != Status::kOk) {
          throw py::value_error(err.message);
        }
        char host[INET_ADDRSTRLEN] = "";
        inet_ntop(AF_INET, &ep.addr.sin_addr, host, sizeof host);
        return py::make_tuple(std::string(host), static_cast<int>(ntohs(ep.addr.sin_port)));
      },
      py::arg("flag"), py::arg("text"), py::arg("allow_remote") = false, py::arg("port_zero_ok") = true,
      "(host, port) of udp://HOST:PORT by lqtrack-plant's rule (loopback unless allow_remote); "
      "ValueError with its one-line message otherwise.");
}

}  // namespace lqtrack::bindings
