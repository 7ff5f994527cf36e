"""Benchmark: stream a large laser job to the GRBL simulator over a pseudo-terminal.

Streams N short G1 lines (default 10 000) through a real pseudo-terminal and
pyserial at 115200 baud, first with character counting, then with
send-response, and prints for each: bytes/s achieved against the link's limit
(115200 baud = 11 520 bytes/s at 10 bits per byte), acknowledged lines/s, and
the receive buffer's peak fill as seen by the simulator (never over 128) and
by the driver's count.

A pseudo-terminal has no baud rate, so the simulator paces both directions at
the link rate (a token bucket of 11 520 bytes/s). Motion runs ``--time-scale``
times faster than programmed so that the planner is not the bottleneck: the
figure measures the link and the streaming protocol.

Run::

    python benchmarks/bench_laser_stream.py [--lines 10000] [--baud 115200] [--skip-response]
"""

from __future__ import annotations

import argparse
import random
import time

from controller.grbl.driver import GrblDriver, Outcome, StreamMode
from controller.grbl.program import prepare
from controller.mock import GrblSimulator
from controller.transports import SerialTransport


def make_job(lines: int, seed: int = 1) -> str:
    rng = random.Random(seed)
    out = ["G90G21", "M4S600", "G1F6000"]
    x = y = 50.0
    for _ in range(lines):
        x = min(300.0, max(0.0, x + rng.uniform(-1.5, 1.5)))
        y = min(300.0, max(0.0, y + rng.uniform(-1.5, 1.5)))
        out.append(f"G1X{x:.3f}Y{y:.3f}")
    out.append("M5")
    return "\n".join(out) + "\n"


def run(mode: StreamMode, lines: int, baud: int, time_scale: float) -> dict:
    sim = GrblSimulator(baud=baud, time_scale=time_scale)
    path = sim.attach_pty()
    driver = GrblDriver(SerialTransport(path, baud), banner_timeout=0.3)
    try:
        driver.connect()
        program = prepare(make_job(lines), name="bench.gcode", rapid=driver.info.rapid)
        start = time.perf_counter()
        result = driver.stream(program, mode=mode, wait_idle=False)
        elapsed = time.perf_counter() - start
        if result.outcome is not Outcome.DONE:
            raise SystemExit(f"stream ended {result.outcome}: {result.error}")
        limit = baud / 10.0
        return {
            "mode": mode.value,
            "lines": result.lines_acked,
            "bytes": result.bytes_acked,
            "seconds": elapsed,
            "bytes_per_s": result.bytes_acked / elapsed,
            "link_limit": limit,
            "link_fraction": result.bytes_acked / elapsed / limit,
            "lines_per_s": result.lines_acked / elapsed,
            "rx_peak_device": sim.rx_peak,
            "rx_peak_driver": result.peak_in_flight,
            "rx_dropped": sim.rx_dropped,
        }
    finally:
        driver.close()
        sim.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--lines", type=int, default=10_000)
    parser.add_argument("--baud", type=int, default=115_200)
    parser.add_argument("--time-scale", type=float, default=1000.0)
    parser.add_argument("--skip-response", action="store_true", help="only character counting")
    args = parser.parse_args()
    modes = [StreamMode.CHARACTER_COUNTING] + ([] if args.skip_response else [StreamMode.SEND_RESPONSE])
    rows = [run(mode, args.lines, args.baud, args.time_scale) for mode in modes]
    print(f"{args.lines} G1 lines over a pseudo-terminal paced at {args.baud} baud "
          f"(limit {args.baud / 10:.0f} bytes/s), motion x{args.time_scale:g}")
    header = f"{'mode':<10} {'bytes/s':>9} {'of limit':>9} {'lines/s':>8} {'seconds':>8} {'RX peak dev/drv':>16} {'dropped':>8}"
    print(header)
    for row in rows:
        print(
            f"{row['mode']:<10} {row['bytes_per_s']:>9.0f} {row['link_fraction']:>8.1%} "
            f"{row['lines_per_s']:>8.0f} {row['seconds']:>8.2f} "
            f"{row['rx_peak_device']:>8d}/{row['rx_peak_driver']:<7d} {row['rx_dropped']:>8d}"
        )
    if len(rows) == 2:
        print(f"character counting is {rows[0]['bytes_per_s'] / rows[1]['bytes_per_s']:.2f}x send-response")
    ok = rows[0]["link_fraction"] >= 0.9 and all(r["rx_peak_device"] <= 128 and r["rx_dropped"] == 0 for r in rows)
    print("target (>= 90 % of the link, buffer never over 128):", "met" if ok else "NOT met")


if __name__ == "__main__":
    main()
