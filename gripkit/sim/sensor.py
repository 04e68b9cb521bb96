"""A simulated GelSight Mini: synthetic frames of one agent's contact, delivered on the sim clock's frame times.

Frame k exists from time `phase + k/fps`; it is rendered on demand from `world.state(t_k)` when a read first
needs it, so nothing is rendered that nobody reads. Reads behave like the real reader's latest-frame buffer:
`read_latest` returns the newest frame and never one older than a frame period, `read_next` waits (on the
injected clock: a `SimClock` jumps at once) for the first frame newer than a counter. A `latency_s` delays
what a frame shows behind when it is delivered (camera, USB and decoding on hardware). Faults for tests: a
stall (no more frames: reads time out naming the serial) and periodically dropped or duplicated frames.
"""

from __future__ import annotations

import math
import threading
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from gripkit.clock import Clock
from gripkit.drivers.agents import agent_index
from gripkit.drivers.base import TactileFrame, TactileSensor
from gripkit.drivers.sensor_bookkeeping import ReadStats, SensorBookkeeping
from gripkit.errors import SensorError, UsageError
from gripkit.sim.latency import MAX_LATENCY_S
from gripkit.sim.tactile import RenderedFrame, TactileRenderer
from gripkit.sim.world import ContactState, World, WorldState

_EPS = 1e-9


@dataclass(frozen=True)
class SimGroundTruth:
    """What produced one simulated frame: the world at its time and the renderer's ground truth."""

    counter: int
    timestamp_s: float
    world: WorldState
    contact: ContactState
    rendered: RenderedFrame


class SimTactileSensor(SensorBookkeeping, TactileSensor):
    """The `TactileSensor` of one simulated agent (1 or 2), rendering `world` on `clock`'s frame times."""

    def __init__(
        self,
        serial: str,
        world: World,
        agent: int,
        clock: Clock,
        *,
        fps: float = 25.0,
        renderer: TactileRenderer | None = None,
        phase_s: float | None = None,
        warmup_frames: int = 10,
        latency_s: float = 0.0,
    ) -> None:
        agent_index(agent, f"sensor {serial}: agent")
        if not (math.isfinite(fps) and fps > 0):
            raise UsageError(f"sensor {serial}: fps must be a positive number, got {fps!r}")
        if not (math.isfinite(latency_s) and 0.0 <= latency_s <= MAX_LATENCY_S):
            raise UsageError(f"sensor {serial}: latency must be 0 to {MAX_LATENCY_S * 1000:g} ms, got {latency_s!r} s")
        if warmup_frames < 0:
            raise UsageError(f"sensor {serial}: warmup_frames must be >= 0, got {warmup_frames}")
        self.serial = serial
        self.agent = agent
        self.fps = float(fps)
        self.world = world
        self.renderer = renderer or TactileRenderer(serial)
        self.frame_size = self.renderer.frame_size
        self._where = f"sensor {serial}"
        self._clock = clock
        self._period_s = 1.0 / self.fps
        # free-running cameras are not in step with each other: a phase fixed by the serial unless given
        self._phase_s = (zlib.crc32(serial.encode()) % 1000) / 1000 * self._period_s if phase_s is None else phase_s
        self._warmup = int(warmup_frames)
        self.latency_s = float(latency_s)
        self._lock = threading.RLock()
        self._started = False
        self._start_k = 0
        self._first_k = 0
        self._stalled_from_s: float | None = None
        self._drop_every = 0
        self._duplicate_every = 0
        self._cache: dict[int, tuple[TactileFrame, SimGroundTruth]] = {}
        self._stats = ReadStats()
        self._last_truth: SimGroundTruth | None = None
        self._reference: np.ndarray | None = None

    # -- frame times --------------------------------------------------------------------------------------

    def frame_time_s(self, k: int) -> float:
        """When frame k exists on the clock."""
        return self._phase_s + k * self._period_s

    def _slot_at(self, t: float) -> int:
        return math.floor((t - self._phase_s) * self.fps + 1e-6)

    def _content_of(self, k: int) -> int | None:
        """Which frame the device delivers in slot k: k itself, an earlier one when duplicated, None if none."""
        if k < self._first_k or self._is_dropped(k):
            return None
        if self._stalled_from_s is not None and self.frame_time_s(k) >= self._stalled_from_s - _EPS:
            return None
        if self._duplicate_every and k % self._duplicate_every == 0:
            return self._content_of(k - 1)
        return k

    def _is_dropped(self, k: int) -> bool:
        return bool(self._drop_every) and k % self._drop_every == 0

    def _dropped_between(self, after: int, before: int) -> int:
        """Slots strictly between two returned frames in which the device delivered nothing (lost frames)."""
        if not self._drop_every:
            return 0
        return sum(1 for k in range(after + 1, before) if self._is_dropped(k))

    def _next_new_slot(self, after_k: int, horizon_s: float) -> int | None:
        """The first slot after `after_k` that delivers a frame newer than `after_k`, if one exists by `horizon_s`."""
        k = after_k + 1
        while self.frame_time_s(k) <= horizon_s + _EPS:
            content = self._content_of(k)
            if content is not None and content > after_k:
                return k
            if self._stalled_from_s is not None and self.frame_time_s(k) >= self._stalled_from_s:
                return None
            k += 1
        return None

    # -- TactileSensor ------------------------------------------------------------------------------------

    def start(self) -> None:
        """Begin delivering: the first `warmup_frames` frames (the dark ones) are discarded, as the real
        reader does, so start waits on the clock until the first kept frame exists."""
        with self._lock:
            if self._started:
                return
            now = self._clock.now()
            self._start_k = math.ceil((now - self._phase_s) * self.fps - 1e-6)
            self._first_k = self._start_k + self._warmup
            self._started = True
            self._cache.clear()
            self._stats.restart()
            wait = self.frame_time_s(self._first_k) - now
        self._clock.sleep(max(0.0, wait))

    def read_latest(self, timeout_s: float = 1.0) -> TactileFrame:
        with self._lock:
            self._require_started()
            deadline = self._clock.now() + timeout_s
            while True:
                now = self._clock.now()
                k = self._slot_at(now)
                content = self._content_of(k)
                if content is not None and now - self.frame_time_s(k) <= self._period_s + _EPS:
                    return self._deliver(content)
                following = self._next_new_slot(k, deadline)
                if following is None:
                    self._time_out(deadline, timeout_s)
                self._clock.sleep(max(0.0, self.frame_time_s(following) - now))

    def read_next(self, after_counter: int, timeout_s: float = 1.0) -> TactileFrame:
        with self._lock:
            self._require_started()
            now = self._clock.now()
            deadline = now + timeout_s
            latest = self._latest_content(now)
            if latest is not None and latest > after_counter:
                return self._deliver(latest)
            following = self._next_new_slot(max(after_counter, self._slot_at(now)), deadline)
            if following is None:
                self._time_out(deadline, timeout_s)
            self._clock.sleep(max(0.0, self.frame_time_s(following) - now))
            content = self._content_of(following)
            assert content is not None
            return self._deliver(content)

    @property
    def last_ground_truth(self) -> SimGroundTruth | None:
        """The ground truth of the last frame a read returned (None before the first read)."""
        return self._last_truth

    def close(self) -> None:
        with self._lock:
            self._started = False
            self._cache.clear()

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "simulated": True, "agent": self.agent, "fps": self.fps,
                "latency_ms": self.latency_s * 1000.0}

    # -- fault injection ------------------------------------------------------------------------------------

    def stall(self) -> None:
        """Stop delivering from now on: reads wait out their timeout and raise `SensorError`."""
        with self._lock:
            self._stalled_from_s = self._clock.now()

    def resume(self) -> None:
        """Deliver again from the next frame time after a `stall`."""
        with self._lock:
            self._stalled_from_s = None

    def inject_faults(self, *, drop_every: int = 0, duplicate_every: int = 0) -> None:
        """Drop every n-th frame (never delivered: a counter gap) and/or deliver the previous frame again in
        every m-th slot (a read returning it again counts a duplicate); 0 switches a fault off."""
        for name, value in (("drop_every", drop_every), ("duplicate_every", duplicate_every)):
            if value != 0 and value < 2:
                raise UsageError(f"sensor {self.serial}: {name} must be 0 (off) or >= 2, got {value}")
        with self._lock:
            self._drop_every, self._duplicate_every = int(drop_every), int(duplicate_every)

    # -- internals ----------------------------------------------------------------------------------------

    def _require_started(self) -> None:
        if not self._started:
            raise SensorError(f"{self._where} is not started (call start() first)")

    def _time_out(self, deadline: float, timeout_s: float) -> None:
        self._clock.sleep(max(0.0, deadline - self._clock.now()))
        raise SensorError(f"{self._where}: no frame within {timeout_s:g} s (sensor stalled?)")

    def _latest_content(self, now: float) -> int | None:
        """The newest frame delivered by `now` (a dropped slot leaves the one before it newest)."""
        k = self._slot_at(now)
        if self._stalled_from_s is not None:
            k = min(k, math.ceil((self._stalled_from_s - self._phase_s) * self.fps - 1e-6) - 1)
        for slot in range(k, self._first_k - 1, -1):  # drops and duplicates are periodic: a few steps at most
            content = self._content_of(slot)
            if content is not None:
                return content
        return None

    def _deliver(self, k: int) -> TactileFrame:
        frame, truth = self._render(k)
        self._stats.returned(k, lost_between=self._dropped_between)
        self._last_truth = truth
        return frame

    def _render(self, k: int) -> tuple[TactileFrame, SimGroundTruth]:
        cached = self._cache.get(k)
        if cached is not None:
            return cached
        t = self.frame_time_s(k)
        state = self.world.state(t - self.latency_s)  # what the gel showed at exposure, delivered at t
        contact = state.agent(self.agent)
        rendered = self.renderer.render(contact, self.world.object, k - self._start_k)
        frame = TactileFrame(image=rendered.image, timestamp_s=t, counter=k, serial=self.serial)
        truth = SimGroundTruth(counter=k, timestamp_s=t, world=state, contact=contact, rendered=rendered)
        self._cache = {j: v for j, v in self._cache.items() if j == k - 1}  # keep the previous for duplicates
        self._cache[k] = (frame, truth)
        return frame, truth
