"""How long one gripper exchange takes through the real driver and the emulator, and how fast we can poll.

    .venv/bin/python benches/bench_robotiq.py [--seconds S]

Prints, for loopback TCP (RTU framing) and for the pseudo-terminal: median and p99 of one FC23
command+status exchange (`RobotiqGripper.move`), and the status-poll rate (`status()` back to back, FC04).
Targets: TCP median <= 1 ms, p99 <= 3 ms, polling >= 500 Hz; pty median <= 3 ms.
By default the emulator runs in this process, as in the simulated rig (client and slave share the GIL);
`--separate` runs it as `gripkit sim gripper` in its own process, as a real gripper would be.
With `--profile` it also shows where the time of the TCP exchanges goes.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import statistics
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _timing import p99, timed

from gripkit.clock import Clock, RealClock, SimClock
from gripkit.drivers.robotiq.driver import RobotiqGripper
from gripkit.sim.gripper_model import GripperModel
from gripkit.sim.robotiq_emulator import RobotiqEmulator


@contextlib.contextmanager
def in_process(transport: str) -> Iterator[tuple[RobotiqGripper, Clock]]:
    clock = SimClock()
    with RobotiqEmulator(GripperModel(clock=clock, activation_s=0.0)) as emulator:
        if transport == "tcp":
            gripper = RobotiqGripper.open_tcp(*emulator.serve_tcp(), clock=clock)
        else:
            gripper = RobotiqGripper.open_serial(emulator.serve_pty(), clock=clock)
        with gripper:
            yield gripper, clock


@contextlib.contextmanager
def separate_process(transport: str) -> Iterator[tuple[RobotiqGripper, Clock]]:
    command = [
        sys.executable,
        "-m",
        "gripkit.cli",
        "sim",
        "gripper",
        *(["--tcp", "0"] if transport == "tcp" else []),
    ]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert process.stdout is not None
        address = process.stdout.readline().strip()
        clock = RealClock()
        if transport == "tcp":
            host, port = address.rsplit(":", 1)
            gripper = RobotiqGripper.open_tcp(host, int(port), clock=clock)
        else:
            gripper = RobotiqGripper.open_serial(address, clock=clock)
        with gripper:
            yield gripper, clock
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=10)


def bench(transport: str, seconds: float, separate: bool) -> dict[str, float]:
    with (separate_process if separate else in_process)(transport) as (gripper, clock):
        gripper.activate()
        targets = iter(range(10**9))

        def move() -> None:
            gripper.move(20.0 + next(targets) % 40)  # a new target every time: a real command
            if isinstance(clock, SimClock):
                clock.advance(0.005)

        timed(move, 0.2)  # warm up
        exchanges = timed(move, seconds)
        polls = timed(gripper.status, seconds)
    return {
        "median_ms": statistics.median(exchanges),
        "p99_ms": p99(exchanges),
        "n": len(exchanges),
        "poll_hz": len(polls) / (sum(polls) / 1000.0),
        "poll_median_ms": statistics.median(polls),
    }


def profile_tcp(seconds: float) -> None:
    import cProfile
    import pstats

    clock = SimClock()
    with RobotiqEmulator(GripperModel(clock=clock, activation_s=0.0)) as emulator:
        with RobotiqGripper.open_tcp(*emulator.serve_tcp(), clock=clock) as gripper:
            gripper.activate()
            profiler = cProfile.Profile()
            profiler.enable()
            timed(lambda: gripper.move(40.0), seconds)
            profiler.disable()
    pstats.Stats(profiler).sort_stats("tottime").print_stats(12)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=1.5, help="measuring time per figure")
    parser.add_argument("--separate", action="store_true", help="run the emulator in its own process")
    parser.add_argument("--profile", action="store_true", help="profile the client side of the TCP exchanges")
    args = parser.parse_args()
    where = "its own process" if args.separate else "this process"
    print(f"emulator in {where}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    targets = {"tcp": (1.0, 3.0, 500.0), "pty": (3.0, None, None)}
    for transport in ("tcp", "pty"):
        figures = bench(transport, args.seconds, args.separate)
        median_target, p99_target, poll_target = targets[transport]
        notes = [
            f"median target <= {median_target:g} ms: "
            f"{'ok' if figures['median_ms'] <= median_target else 'MISS'}"
        ]
        if p99_target is not None:
            notes.append(
                f"p99 target <= {p99_target:g} ms: {'ok' if figures['p99_ms'] <= p99_target else 'MISS'}"
            )
        if poll_target is not None:
            notes.append(
                f"poll target >= {poll_target:g} Hz: {'ok' if figures['poll_hz'] >= poll_target else 'MISS'}"
            )
        print(
            f"{transport:>3}: FC23 exchange median {figures['median_ms']:.3f} ms, "
            f"p99 {figures['p99_ms']:.3f} ms "
            f"(n={figures['n']:.0f}); status poll {figures['poll_hz']:.0f} Hz "
            f"(median {figures['poll_median_ms']:.3f} ms)  [{'; '.join(notes)}]"
        )
    if args.profile:
        profile_tcp(args.seconds)


if __name__ == "__main__":
    main()
