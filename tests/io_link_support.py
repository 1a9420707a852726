"""The I/O link's frame (docs/io-protocol.md), written here from the document for the tests:
an independent encoder and decoder, the two executables started as processes, and a lossy
proxy between them."""

from __future__ import annotations

import json
import random
import re
import socket
import struct
import subprocess
import threading
import zlib
from pathlib import Path

MAGIC, VERSION = 0x4F49514C, 1
OUTPUTS, INPUTS, END = 1, 2, 3
FRESH = 1
HEADER = struct.Struct("<IHBBIHHQqdd")  # 48 bytes


def frame(kind: int, session: int, seq: int, tick: int, values=(), truth=(), *, flags: int = 0,
          period: float = 0.01, t0: float = 0.0, version: int = VERSION) -> bytes:
    body = HEADER.pack(MAGIC, version, kind, flags, session, len(values), len(truth), seq,
                       tick, period, t0)
    body += struct.pack(f"<{len(values) + len(truth)}d", *values, *truth)
    return body + struct.pack("<I", zlib.crc32(body))


def parse(data: bytes) -> dict:
    """A frame as the document describes it; asserts the checks a receiver makes."""
    assert len(data) >= HEADER.size + 4
    magic, version, kind, flags, session, n, nt, seq, tick, period, t0 = HEADER.unpack_from(data)
    assert (magic, version) == (MAGIC, VERSION)
    assert len(data) == HEADER.size + 8 * (n + nt) + 4
    assert struct.unpack_from("<I", data, len(data) - 4)[0] == zlib.crc32(data[:-4])
    vals = struct.unpack_from(f"<{n + nt}d", data, HEADER.size)
    return {"kind": kind, "flags": flags, "session": session, "seq": seq, "tick": tick,
            "period": period, "t0": t0, "values": list(vals[:n]), "truth": list(vals[n:])}


def reseal(data: bytes) -> bytes:
    """data with its CRC recomputed (a mutation the CRC cannot catch)."""
    return data[:-4] + struct.pack("<I", zlib.crc32(data[:-4]))


def counters(stderr: str, side: str) -> dict:
    for line in stderr.splitlines():
        if line.startswith('{"io"'):
            c = json.loads(line)["io"]
            if c["side"] == side:
                return c
    raise AssertionError(f"no {side} counters in: {stderr!r}")


class PlantProcess:
    """lqtrack-plant (or another plant process: a command as a list) on a free loopback port."""

    def __init__(self, exe: Path | str | list[str], plant: Path, *extra: str,
                 env: dict | None = None):
        cmd = [str(a) for a in exe] if isinstance(exe, list) else [str(exe)]
        self.proc = subprocess.Popen([*cmd, "--plant", str(plant), "--listen",
                                      "udp://127.0.0.1:0", *extra], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, env=env)
        line = self.proc.stdout.readline()
        m = re.fullmatch(r"listening on udp://127\.0\.0\.1:(\d+)\n", line)
        assert m, (line, self.proc.stderr.read() if self.proc.poll() is not None else "")
        self.port = int(m.group(1))
        self.url = f"udp://127.0.0.1:{self.port}"

    def finish(self, timeout: float = 60) -> tuple[int, str]:
        """Waits for it to exit (--sessions), returns its status and stderr."""
        _, err = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, err

    def stop(self) -> tuple[int, str]:
        if self.proc.poll() is None:
            self.proc.terminate()
        return self.finish()


class LossyProxy:
    """Forwards datagrams between the controller and the plant, dropping each with probability
    `loss` (seeded), and records what it delivered."""

    def __init__(self, plant_port: int, loss: float, seed: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.plant = ("127.0.0.1", plant_port)
        self.rng = random.Random(seed)
        self.loss = loss
        self.dropped = {"outputs": 0, "inputs": 0}
        self.to_plant: list[dict] = []    # outputs frames delivered
        self.to_ctl: list[dict] = []      # inputs frames delivered
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        """Until it has forwarded the controller's end frame."""
        controller = None
        while True:
            try:
                data, src = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            f = parse(data)
            if src == self.plant:
                lost = self.rng.random() < self.loss
                if lost:
                    self.dropped["inputs"] += 1
                else:
                    self.to_ctl.append(f)
                    self.sock.sendto(data, controller)
            else:
                controller = src
                lost = f["kind"] == OUTPUTS and f["tick"] > 0 and self.rng.random() < self.loss
                if lost:
                    self.dropped["outputs"] += 1
                else:
                    self.to_plant.append(f)
                    self.sock.sendto(data, self.plant)
                if f["kind"] == END:
                    return


def mutants(rng: random.Random, good: bytes, session: int, seq: int, tick: int, kind: int,
             n: int, nt: int):
    """(datagram, the counter it must land in) for one burst: every class of bad frame the
    document lists. seq is above every sequence number the victim has accepted."""
    def valid(**kw):
        args = dict(kind=kind, session=session, seq=seq, tick=tick,
                    values=[0.5] * n, truth=[0.25] * nt, flags=FRESH if kind == INPUTS else 0)
        args.update(kw)
        k, s, q, t = args.pop("kind"), args.pop("session"), args.pop("seq"), args.pop("tick")
        return frame(k, s, q, t, **args)

    out = []
    for _ in range(rng.randrange(8, 24)):  # random bytes, any length (0 included)
        out.append((rng.randbytes(rng.randrange(0, 1200)), "malformed"))
    for _ in range(rng.randrange(8, 24)):  # one bit flipped anywhere: the CRC (or an earlier check)
        b = bytearray(good)
        b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        out.append((bytes(b), "malformed"))
    out.append((good[:-1], "malformed"))                            # truncated
    out.append((good + b"\0", "malformed"))                         # trailing byte
    out.append((reseal(good[:4] + b"\x02\x00" + good[6:]), "malformed"))  # version 2
    out.append((valid(values=[float("nan")] * n), "malformed"))
    out.append((valid(values=[float("inf")] + [0.0] * (n - 1)), "malformed"))
    out.append((valid(period=float("nan")), "malformed"))
    out.append((valid(values=[0.5] * (n + 1)), "malformed"))        # another channel count
    out.append((valid(kind=INPUTS if kind == OUTPUTS else OUTPUTS,
                      truth=[] if kind == INPUTS else [0.0] * nt), "malformed"))  # wrong direction
    out.append((valid(flags=0x80), "malformed"))                    # an unknown flag bit
    out.append((valid(session=0), "malformed"))
    out.append((struct.pack("<I", 0) + good[4:], "malformed"))      # magic
    out.append((valid(session=session ^ 0x5A5A5A5A), "foreign"))    # another session
    return out
