"""The plant's end of the I/O link (docs/io-protocol.md) for a plant written in Python: the
session rules of lqtrack-plant (cpp/host/src/plant_server.cpp) over the C++ frame codec
(``_runtime.decode_frame`` / ``encode_frame``: length, magic, version, counts, CRC, kind and
flags, session, finiteness). Then the sender (the session's peer), the session, the sequence
number and the tick are checked here as there; a frame that fails any check is counted and
dropped, never a plant input.

Lockstep: each valid outputs frame of tick k writes the D/A, steps the plant to tick k (the
ticks of lost frames with the D/A held) and answers with the sample of tick k. Paced
(``realtime``), that answer goes out no earlier than k periods after tick 0 on the monotonic
clock."""

from __future__ import annotations

import socket
import sys
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from lqtrack import _runtime
from lqtrack.errors import InputError
from lqtrack.plant.card import Card

SESSION_IDLE_S = 5.0  # a controller silent this long has gone: the plant is free again
COUNTERS = ("sent", "received", "accepted", "timeouts", "malformed", "foreign", "duplicate",
            "out_of_order", "send_failed", "socket_errors", "rejected_writes")


class Plant(Protocol):
    def set_period(self, T: float) -> None: ...
    def reset(self) -> None: ...
    def step(self, u: np.ndarray) -> None: ...
    def sense(self) -> np.ndarray: ...
    def true_outputs(self) -> np.ndarray: ...


def bind(url: str, allow_remote: bool) -> socket.socket:
    """A UDP socket on udp://HOST:PORT by lqtrack-plant's rule (loopback unless allow_remote)."""
    try:
        host, port = _runtime.parse_udp_url("--listen", url, allow_remote, True)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise InputError(f"cannot listen on udp://{host}:{port}: {exc.strerror or exc}") from None
    return sock


class PlantLink:
    """One plant and its card served to one controller at a time."""

    def __init__(self, sock: socket.socket, plant: Plant, card: Card, *, outputs: int,
                 inputs: int, dropout_limit: int, realtime: bool = False,
                 warn: Callable[[str], None] | None = None):
        self.sock, self.plant, self.card = sock, plant, card
        self.nout, self.nin = outputs, inputs
        self.max_gap = dropout_limit + 2  # a correct controller faults before it skips more
        self.realtime = realtime
        self.warn = warn or (lambda line: print(line, file=sys.stderr, flush=True))
        self.c = dict.fromkeys(COUNTERS, 0)
        self.warned: set[str] = set()  # each reason a session was refused, said once
        self.active = False
        self.sessions = 0
        self.peer: tuple[str, int] | None = None
        self.session = 0
        self.last_seq = self.seq = 0
        self.tick = 0
        self.period: float | None = None
        self.t0: float | None = None
        self.last_valid = self.start = 0.0
        self.y = np.zeros(inputs)

    def _start(self, f: dict) -> None:
        if f["period"] != self.period or f["t0"] != self.t0:
            self.plant.set_period(f["period"])
            self.period, self.t0 = f["period"], f["t0"]
        if len(f["values"]) != self.nout:
            raise InputError(f"a controller with {len(f['values'])} outputs, the plant has "
                             f"{self.nout}")
        self.plant.reset()
        self.card.reset()
        self.session, self.last_seq, self.seq, self.tick = f["session"], f["seq"], 0, 0
        self.active = True
        self.y = np.zeros(self.nin)

    def _reply(self, tick: int) -> None:
        s = self.card.sample(self.plant.sense())
        # a value the card could not make goes out as a stale sample with the last finite ones
        fresh = bool(np.all(np.isfinite(s)))
        if fresh:
            self.y = s
        truth = self.plant.true_outputs()
        truth = np.where(np.isfinite(truth), truth, 0.0)
        self.seq += 1
        data = _runtime.encode_frame(_runtime.FRAME_INPUTS, _runtime.FRAME_FRESH if fresh else 0,
                                     self.session, self.seq, tick, self.period, self.t0,
                                     list(self.y), list(truth))
        self.c["sent"] += 1
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            self.c["send_failed"] += 1

    def _pace(self, tick: int) -> None:
        delay = self.start + tick * self.period - time.monotonic()
        if delay > 0:
            time.sleep(delay)

    def handle(self, data: bytes, src: tuple[str, int]) -> None:
        c = self.c
        c["received"] += 1
        if self.active and src != self.peer:
            c["foreign"] += 1
            return
        err, f = _runtime.decode_frame(data)
        if err != "ok" or f["kind"] == _runtime.FRAME_INPUTS or not f["period"] > 0.0:
            c["malformed"] += 1
            return
        kind = f["kind"]
        if kind == _runtime.FRAME_OUTPUTS and f["tick"] == 0 and (
                not self.active or f["session"] != self.session):
            try:
                self._start(f)
            except InputError as exc:
                c["malformed"] += 1
                if str(exc) not in self.warned:
                    self.warned.add(str(exc))
                    self.warn(f"lqtrack plant-mujoco: session refused: {exc}")
                return
            self.peer = src
            self.last_valid = self.start = time.monotonic()
            c["accepted"] += 1
            self._reply(0)
            return
        if not self.active or f["session"] != self.session:
            c["foreign"] += 1
            return
        if f["seq"] <= self.last_seq:
            c["duplicate"] += 1
            return
        if kind == _runtime.FRAME_END:
            self.last_seq = f["seq"]
            self.active = False
            self.sessions += 1
            c["accepted"] += 1
            return
        if len(f["values"]) != self.nout or f["period"] != self.period or f["t0"] != self.t0:
            c["malformed"] += 1
            return
        if f["tick"] <= self.tick or f["tick"] - self.tick > self.max_gap:
            c["out_of_order"] += 1
            return
        self.last_seq = f["seq"]
        self.last_valid = time.monotonic()
        c["accepted"] += 1
        while self.tick < f["tick"] - 1:  # lost frames: the D/A held its value
            self.plant.step(self.card.dac)
            self.tick += 1
        self.card.write(np.asarray(f["values"]))
        self.plant.step(self.card.dac)
        self.tick = f["tick"]
        if self.realtime:
            self._pace(self.tick)
        self._reply(self.tick)

    def serve(self, sessions: int = 0, stopped: Callable[[], bool] = lambda: False) -> None:
        """Until `sessions` sessions have ended (0: no limit) or stopped()."""
        self.sock.settimeout(0.1)
        while not stopped() and (sessions == 0 or self.sessions < sessions):
            if self.active and time.monotonic() - self.last_valid > SESSION_IDLE_S:
                self.active = False
            try:
                data, src = self.sock.recvfrom(_runtime.FRAME_MAX_BYTES + 1)
            except TimeoutError:
                continue
            except InterruptedError:
                continue
            except OSError:
                self.c["socket_errors"] += 1
                continue
            self.handle(data, src)

    def counters_line(self) -> str:
        body = ", ".join(f'"{k}": {self.c[k]}' for k in COUNTERS)
        return f'{{"io": {{"side": "plant", {body}}}}}'
