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
