"""STM32 link benchmark: codec throughput, round-trip time over a pty, sim-link CPU cost.

    python benchmarks/bench_link.py [--seconds 2] [--repeats 3]

Prints medians over repeats, each next to a baseline measured in the same run:
- codec: frames/s to encode and to decode, against one binascii.crc_hqx call on the same
  frame bytes (a C call of known cost; the ratio says how many CRCs one frame costs);
- RTT: `wmrtrack emulate --pty` in its own process, SerialLink sending TORQUE at 200 Hz;
  RTT is send → first telemetry echoing the sequence number (includes up to one 5 ms
  telemetry period of waiting) and PARAM_GET → PARAM_VALUE (a direct reply). Baseline: a
  bare pty echo process bouncing the same number of bytes;
- sim: CPU seconds per simulated second of ProtocolSimLink, against the plant alone.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
import timeit
import tty

from wmrtrack.control.types import Pose, Torques
from wmrtrack.drivers.link_host import percentile
from wmrtrack.drivers.protocol import (
    FrameDecoder,
    Param,
    TelemetryMsg,
    Torque,
    decode_message,
    encode_message,
)
from wmrtrack.drivers.serial_link import SerialLink
from wmrtrack.drivers.sim.plant import PlantConfig, RobotPlant
from wmrtrack.drivers.sim.sim_link import ProtocolSimLink

try:  # single core, as the rule for every benchmark here says (cv2 is not used otherwise)
    import cv2

    cv2.setNumThreads(1)
except ImportError:  # pragma: no cover
    pass

ECHO = r"""
import os, sys, tty
m, s = os.openpty(); tty.setraw(s); print(os.ttyname(s), flush=True)
while True:
    d = os.read(m, 4096)
    if not d: break
    os.write(m, d)
"""


def median_rate(fn, n: int, repeats: int) -> float:
    return statistics.median(n / t for t in timeit.repeat(fn, number=1, repeat=repeats))


def bench_codec(repeats: int) -> list[tuple[str, float, float]]:
    import binascii

    msgs = {"TORQUE": Torque(0.5, -0.25), "TELEMETRY": TelemetryMsg(1, 2.0, 3.0, 0, 0, 1, 0, 5, 0)}
    rows = []
    n = 20_000
    for name, msg in msgs.items():
        wire = encode_message(msg, 7)
        stream = wire * n
        enc = median_rate(lambda m=msg: [encode_message(m, 7) for _ in range(n)], n, repeats)

        def decode(s=stream):
            return [decode_message(f) for f in FrameDecoder().feed(s)]

        dec = median_rate(decode, n, repeats)
        crc = median_rate(
            lambda w=wire: [binascii.crc_hqx(w, 0xFFFF) for _ in range(n)], n, repeats
        )
        rows.append((f"{name} encode ({len(wire)} B)", enc, crc / enc))
        rows.append((f"{name} decode ({len(wire)} B)", dec, crc / dec))
    return rows


def _start(cmd: list[str]) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    path = proc.stdout.readline().strip()
    return proc, path


def bench_rtt(seconds: float, repeats: int) -> list[tuple[str, float, float, int]]:
    echo, path = _start([sys.executable, "-c", ECHO])
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    payload = encode_message(Torque(0.5, 0.5), 1)
    raw = []
    for _ in range(2000):
        t0 = time.perf_counter()
        os.write(fd, payload)
        got = b""
        while len(got) < len(payload):
            got += os.read(fd, 4096)
        raw.append(time.perf_counter() - t0)
    os.close(fd)
    echo.kill()
    echo.wait()
    raw.sort()

    emu, path = _start([sys.executable, "-m", "wmrtrack.app.cli", "emulate", "--pty"])
    echo_p50, echo_p99, ping_p50, ping_p99, n_echo = [], [], [], [], 0
    try:
        with SerialLink(path) as link:
            link.hello()
            for _ in range(repeats):
                link.clear_fault()
                link.arm()
                link.wait_for(lambda: link.health().armed, 1.0)
                before = len(link.host.rtt_samples())
                period = 1.0 / 200.0
                start = time.monotonic()
                k = 0
                while time.monotonic() < start + seconds:
                    k += 1
                    link.send_torque(0.05, -0.05)
                    time.sleep(max(0.0, start + k * period - time.monotonic()))
                link.stop()
                time.sleep(0.05)
                s = sorted(link.host.rtt_samples()[before:])
                n_echo += len(s)
                echo_p50.append(percentile(s, 50))
                echo_p99.append(percentile(s, 99))
                pings = []
                for _ in range(200):
                    link.host.params.pop(Param.WATCHDOG_S, None)
                    t0 = time.monotonic()
                    link.host.param_get(Param.WATCHDOG_S)
                    link.wait_for(lambda: Param.WATCHDOG_S in link.host.params, 0.5)
                    pings.append(time.monotonic() - t0)
                pings.sort()
                ping_p50.append(percentile(pings, 50))
                ping_p99.append(percentile(pings, 99))
    finally:
        emu.terminate()
        emu.wait(timeout=5)
    b50, b99 = percentile(raw, 50), percentile(raw, 99)
    med = statistics.median
    return [
        ("TORQUE -> telemetry echo p50", med(echo_p50), med(echo_p50) / b50, n_echo),
        ("TORQUE -> telemetry echo p99", med(echo_p99), med(echo_p99) / b99, n_echo),
        ("PARAM_GET -> PARAM_VALUE p50", med(ping_p50), med(ping_p50) / b50, 200 * repeats),
        ("PARAM_GET -> PARAM_VALUE p99", med(ping_p99), med(ping_p99) / b99, 200 * repeats),
        ("baseline: bare pty echo p50", b50, 1.0, len(raw)),
        ("baseline: bare pty echo p99", b99, 1.0, len(raw)),
    ]


def bench_sim(repeats: int, sim_s: float = 10.0) -> list[tuple[str, float, float]]:
    steps = round(sim_s / 0.005)

    def sim() -> float:
        link = ProtocolSimLink(RobotPlant(PlantConfig(), Pose(0, 0, 0)), seed=1)
        link.advance(0.01)
        link.arm()
        t0 = time.process_time()
        for _ in range(steps):
            link.telemetry()
            link.send_torque(0.01, 0.01)
            link.advance(0.005)
        return (time.process_time() - t0) / sim_s

    def plant() -> float:
        p = RobotPlant(PlantConfig(), Pose(0, 0, 0))
        p.apply_torque(Torques(0.01, 0.01))
        t0 = time.process_time()
        for _ in range(steps):
            p.advance(0.005)
        return (time.process_time() - t0) / sim_s

    a = statistics.median(sim() for _ in range(repeats))
    b = statistics.median(plant() for _ in range(repeats))
    return [
        ("ProtocolSimLink + plant", a, a / b),
        ("link + board alone (difference)", a - b, (a - b) / b),
        ("baseline: plant alone", b, 1.0),
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="RTT run length per repeat")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    print("codec throughput (median of", max(5, args.repeats), "repeats)")
    print(f"  {'case':<28} {'frames/s':>12} {'cost in crc_hqx calls':>22}")
    for name, rate, ratio in bench_codec(max(5, args.repeats)):
        print(f"  {name:<28} {rate:>12,.0f} {ratio:>22.1f}")

    print(f"\nround-trip time over a pty at 200 Hz (median of {args.repeats} x {args.seconds:g} s)")
    print(f"  {'case':<30} {'ms':>8} {'x bare pty':>11} {'samples':>8}")
    for name, t, ratio, n in bench_rtt(args.seconds, args.repeats):
        print(f"  {name:<30} {t * 1e3:>8.3f} {ratio:>11.1f} {n:>8}")

    print(f"\nsimulation cost, CPU per simulated second (median of {args.repeats})")
    print(f"  {'case':<32} {'ms CPU/sim s':>13} {'x plant':>8}")
    for name, t, ratio in bench_sim(args.repeats):
        print(f"  {name:<32} {t * 1e3:>13.2f} {ratio:>8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
