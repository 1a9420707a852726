"""`lqtrack plant-mujoco --plant PLANT.toml (--mjcf FILE | --urdf FILE) --listen URL`: an arm
simulated by MuJoCo served over the I/O link to `lqtrack-controller --io`, as lqtrack-plant
serves the built-in emulation (docs/arms.md, "MuJoCo plant"; docs/io-protocol.md)."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

import numpy as np

from lqtrack.errors import InputError
from lqtrack.plant.card import PlantFile, read_plant_file
from lqtrack.plant.mujoco_plant import INTEGRATORS


class _Arm:
    """The MuJoCo arm with PLANT.toml's initial state and torque limits; with a state log, the
    joint positions and velocities of every tick's sample, written when the session is over."""

    def __init__(self, arm, pf: PlantFile, state_log: str | None = None):
        self.arm, self.pf = arm, pf
        self.state_log = state_log
        self.T = 0.0
        self.rows: list[tuple[int, np.ndarray]] = []  # (periods stepped, q and q')
        self.steps = 0

    def set_period(self, T: float) -> None:
        self.arm.set_period(T)
        self.T = T

    def reset(self) -> None:
        self.write_state_log()  # the session before this one
        self.arm.reset(self.pf.q0, self.pf.qd0)
        self.steps = 0

    def step(self, u: np.ndarray) -> None:
        self.arm.step(np.clip(u, -self.pf.tau_max, self.pf.tau_max))
        self.steps += 1

    def sense(self) -> np.ndarray:
        s = self.arm.sense()
        if self.state_log is not None:
            self.rows.append((self.steps, s.copy()))
        return s

    def write_state_log(self) -> None:
        """`t,q0..,qd0..` per sample, %.17g, written atomically (one file, the last session)."""
        if self.state_log is None or not self.rows:
            return
        from lqtrack import files

        n = len(self.rows[0][1]) // 2
        head = ",".join(["t", *(f"q{i}" for i in range(n)), *(f"qd{i}" for i in range(n))])
        lines = [head] + [",".join([f"{k * self.T:.17g}", *(f"{v:.17g}" for v in row)])
                          for k, row in self.rows]
        files.write_text(self.state_log, "\n".join(lines) + "\n", "state log")
        self.rows = []

    def true_outputs(self) -> np.ndarray:
        return self.arm.true_outputs()


def serve(args: argparse.Namespace) -> int:
    from lqtrack.plant.link import PlantLink, bind
    from lqtrack.plant.mujoco_plant import MujocoArm, load_model, set_options

    pf = read_plant_file(args.plant)
    if args.state_log is not None and not Path(args.state_log).resolve().parent.is_dir():
        raise InputError(f"{args.state_log}: --state-log: no such directory to write it in")
    model = load_model(mjcf=args.mjcf, urdf=args.urdf)
    set_options(model, args.timestep, args.integrator)
    arm = MujocoArm(model, args.frame, joints=pf.outputs, truth=pf.truth)
    arm.set_period(1.0 / pf.rate_hz)  # refused here, before listening, if the steps misfit
    sock = bind(args.listen, args.allow_remote)
    plant = _Arm(arm, pf, args.state_log)
    link = PlantLink(sock, plant, pf.card, outputs=pf.outputs, inputs=pf.inputs,
                     dropout_limit=pf.dropout_limit, realtime=args.realtime)
    host, port = sock.getsockname()
    print(f"listening on udp://{host}:{port}", flush=True)
    stop: list[int] = []
    old = {s: signal.signal(s, lambda n, _f: stop.append(n))
           for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        link.serve(args.sessions, stopped=lambda: bool(stop))
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        sock.close()
        print(link.counters_line(), file=sys.stderr, flush=True)
        plant.write_state_log()
    return 0


def _count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a count >= 1")
    return n


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plant-mujoco", help="serve an arm simulated by MuJoCo over the I/O link",
        description="Serve the arm of an MJCF or URDF, simulated by MuJoCo, with the card of "
        "PLANT.toml, to one lqtrack-controller --io over UDP (docs/io-protocol.md), in lockstep "
        "or paced at real time. The address is printed as the first line on stdout: "
        "`listening on udp://...`; the link counters as one JSON line on stderr at exit.")
    p.add_argument("--plant", metavar="PLANT.toml", required=True,
                   help="the card, the initial state and the torque limits (as the controller's)")
    model = p.add_mutually_exclusive_group(required=True)
    model.add_argument("--mjcf", metavar="FILE", help="the arm as a MuJoCo XML model")
    model.add_argument("--urdf", metavar="FILE",
                       help="the arm as a URDF (its meshes are not loaded)")
    p.add_argument("--listen", metavar="URL", required=True,
                   help="udp://HOST:PORT to listen on; PORT 0 picks a free port")
    p.add_argument("--frame", default="tip", metavar="NAME",
                   help="site or body whose x, y are the true outputs (default: tip)")
    p.add_argument("--timestep", type=float, metavar="S",
                   help="MuJoCo's step in s, instead of the model's (it must divide the control "
                   "period; a URDF's default is MuJoCo's 0.002)")
    p.add_argument("--integrator", choices=INTEGRATORS,
                   help="MuJoCo's integrator, instead of the model's (a URDF's default: Euler)")
    p.add_argument("--allow-remote", action="store_true",
                   help="allow a HOST outside 127.0.0.0/8 (the link has no authentication)")
    p.add_argument("--sessions", type=_count, default=0, metavar="N",
                   help="exit after N controller runs have ended (default: until a signal)")
    p.add_argument("--realtime", action="store_true",
                   help="pace at real time by the plant's own monotonic clock (default: "
                   "lockstep)")
    p.add_argument("--state-log", metavar="FILE",
                   help="write MuJoCo's joint positions and velocities at every tick's sample "
                   "as CSV (t,q0..,qd0..), once a session has ended (the last session's)")
    p.set_defaults(func=serve)
