"""Success as the paper judges it, from the simulated world's ground truth rather than the controller's view.

A run succeeds when a stable grasp is reached and held for the hold time with no drop, no damage and no slip.
The world says what "stable" is, at every controller tick: the object is held (lifted, the grip carrying its
weight), both grippers touch it, both measured openings have settled (moved at most the loop's tolerance over
the loop's window) and it is not sliding (slip grew by less than a tenth of the slip limit over that window).
The judged hold runs for the hold time from the earliest such tick from which the object stays held and
touched, each opening within the loop's tolerance of where it was then, and the slip under the limit (the run
must last that long, less one window). So a grasp the controller still adjusts by a count or two counts from
where it settles, while a gripper that keeps creeping into the object, however slowly, never settles.

The loop's own contact watch (gOBJ and the tactile contact area) only decides when its hold phase begins: a
watch that never fires leaves the run to its grasp timeout, which the world may still count as a hold, and one
that fires long before the world is stable leaves too little of the run to hold in (the runs hold a margin
longer than the judged hold for this, `gripkit.evaluate.runs.HOLD_MARGIN_S`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from enum import Enum

from gripkit.control.loop import GraspCriteria, TickRecord

SETTLED_SLIP_FRACTION = 0.1
"""A window over which slip grows by less than this fraction of the slip limit counts as not sliding."""


class Outcome(Enum):
    """How one evaluation run ended."""

    SUCCESS = "success"
    APPROACH_FAILED = "approach failed"
    """The grippers never both touched the object."""
    NO_STABLE_GRASP = "no stable grasp"
    """The world never saw the object held, touched by both and settled."""
    HOLD_TOO_SHORT = "hold too short"
    SLIPPED = "slipped"
    LOST = "lost"
    """No longer held or touched by a gripper during the hold (without falling)."""
    UNSETTLED = "unsettled"
    """A gripper's opening wandered off during the hold (by more than the loop's steady tolerance)."""
    DROPPED = "dropped"
    DAMAGED = "damaged"
    FAULT = "fault"
    """The loop stopped on a device, watchdog or other error."""
    CRASHED = "crashed"
    """The run's process died."""


@dataclass(frozen=True)
class WorldSample:
    """The world at one controller tick, as the judge needs it (agent order)."""

    time_s: float
    held: bool
    dropped: bool
    damaged: bool
    in_contact: tuple[bool, bool]
    slip_mm: tuple[float, float]
    opening_mm: tuple[float, float]

    @classmethod
    def of(cls, record: TickRecord) -> WorldSample:
        truth = record.truth
        if truth is None:
            raise ValueError("the judge needs the simulated rig's ground truth in every tick")
        agents = truth["agents"]
        return cls(
            time_s=record.start_s,
            held=bool(truth["held"]),
            dropped=bool(truth["dropped"]),
            damaged=bool(truth["damaged"]),
            in_contact=(bool(agents[0]["in_contact"]), bool(agents[1]["in_contact"])),
            slip_mm=(float(agents[0]["slip_mm"]), float(agents[1]["slip_mm"])),
            opening_mm=(float(record.status[0]["opening_mm"]), float(record.status[1]["opening_mm"])),
        )


@dataclass(frozen=True)
class LoopView:
    """What the judge takes from the loop: its own outcome, and when its contact watch began the hold."""

    outcome: str
    stable_after_s: float | None
    """From the hand-over; None if the loop's watch never saw a stable grasp."""
    approach_failed: bool
    peak_force_n: float


@dataclass(frozen=True)
class Verdict:
    outcome: Outcome
    reason: str
    stable_after_s: float | None
    """From the hand-over to the world's stable grasp; None if it never came."""
    held_s: float
    """The judged hold: from the world's stable grasp to the end of the run."""
    slip_during_hold_mm: float | None


def judge(
    samples: Sequence[WorldSample], handover_s: float | None, hold_s: float, loop: LoopView,
    criteria: GraspCriteria | None = None,
) -> Verdict:
    """The verdict on one run from its controller ticks' world samples (after the approach) and the hand-over
    time; the loop's view only fills in the reasons."""
    criteria = criteria or GraspCriteria()
    if handover_s is None or not samples:
        reason = loop.outcome if loop.approach_failed else f"no controller tick ({loop.outcome})"
        return Verdict(Outcome.APPROACH_FAILED, reason, None, 0.0, None)
    if any(s.damaged for s in samples):
        first = next(s for s in samples if s.damaged)
        return Verdict(Outcome.DAMAGED, f"damaged {first.time_s - handover_s:.1f} s after the hand-over "
                       f"(peak force {loop.peak_force_n:.1f} N)", None, 0.0, None)
    stables = list(_stable_ticks(samples, criteria))
    if not stables:
        dropped = next((s for s in samples if s.dropped), None)
        if dropped is not None:
            return Verdict(Outcome.DROPPED, f"dropped {dropped.time_s - handover_s:.1f} s after the hand-over, "
                           "before a stable grasp", None, 0.0, None)
        return Verdict(Outcome.NO_STABLE_GRASP, _why_never_stable(samples, criteria, loop), None, 0.0, None)
    windows = _HoldWindows(samples, hold_s)
    for i in stables:  # the earliest stable tick from which the grasp holds, settled, for the hold time
        if (windows.span_s(i) >= hold_s - criteria.steady_window_s - 1e-6 and windows.holding(i)
                and windows.drift_mm(i) <= criteria.steady_tolerance_mm + 1e-9
                and windows.slip_mm(i) < criteria.no_slip_mm):
            return Verdict(Outcome.SUCCESS, f"held {windows.span_s(i):.1f} s", samples[i].time_s - handover_s,
                           windows.span_s(i), windows.slip_mm(i))
    return _failure(samples, stables[0], handover_s, hold_s, loop, criteria)


def _failure(
    samples: Sequence[WorldSample], stable: int, handover_s: float, hold_s: float, loop: LoopView,
    criteria: GraspCriteria,
) -> Verdict:
    """Why the hold that began at the first stable tick failed: the first thing to go wrong in it, in time."""
    start = samples[stable]
    hold = [s for s in samples[stable:] if s.time_s <= start.time_s + hold_s + 1e-9]
    end = hold[-1]
    stable_after = start.time_s - handover_s
    slip = max(end.slip_mm[i] - start.slip_mm[i] for i in (0, 1))
    held = end.time_s - start.time_s
    for s in hold:
        since = s.time_s - start.time_s
        if s.dropped:
            return Verdict(Outcome.DROPPED, f"dropped {since:.1f} s into the hold", stable_after, since, slip)
        if not s.held or not all(s.in_contact):
            what = "no longer held" if not s.held else f"agent {s.in_contact.index(False) + 1} out of contact"
            return Verdict(Outcome.LOST, f"{what} {since:.1f} s into the hold", stable_after, since, slip)
        drift = [s.opening_mm[a] - start.opening_mm[a] for a in (0, 1)]
        worst = max((0, 1), key=lambda a: abs(drift[a]))
        if abs(drift[worst]) > criteria.steady_tolerance_mm + 1e-9:
            return Verdict(
                Outcome.UNSETTLED,
                f"agent {worst + 1}'s opening moved {drift[worst]:+.2f} mm in the first {since:.1f} s of the hold "
                f"and settled for no whole hold after (settled: within {criteria.steady_tolerance_mm:g} mm)",
                stable_after, since, slip,
            )
    if slip >= criteria.no_slip_mm:
        return Verdict(Outcome.SLIPPED, f"slipped {slip:.2f} mm during the hold (limit {criteria.no_slip_mm:g} mm)",
                       stable_after, held, slip)
    watch = loop.stable_after_s
    early = "" if watch is None or watch >= stable_after else (
        f"; the loop's contact watch began its hold {stable_after - watch:.1f} s before the world was stable")
    return Verdict(Outcome.HOLD_TOO_SHORT, f"held {held:.1f} of {hold_s:g} s by the world{early}",
                   stable_after, held, slip)


class _HoldWindows:
    """For each tick i, the hold from it: the ticks up to `hold_s` later (or the run's end), whether all of them
    hold the object, how far either opening strays from tick i's and how much either grip slips. Windows only
    move forward, so one pass with monotonic queues answers every start in O(1)."""

    def __init__(self, samples: Sequence[WorldSample], hold_s: float) -> None:
        n = len(samples)
        self._samples = samples
        self._gaps = [0] * (n + 1)  # ticks not holding before i
        for i, s in enumerate(samples):
            self._gaps[i + 1] = self._gaps[i] + (not _holding(s))
        self._last = [0] * n
        self._drift = [0.0] * n
        highs: list[deque[int]] = [deque(), deque()]
        lows: list[deque[int]] = [deque(), deque()]
        k = -1
        for i in range(n):
            while k + 1 < n and samples[k + 1].time_s <= samples[i].time_s + hold_s + 1e-9:
                k += 1
                for a in (0, 1):
                    value = samples[k].opening_mm[a]
                    while highs[a] and samples[highs[a][-1]].opening_mm[a] <= value:
                        highs[a].pop()
                    highs[a].append(k)
                    while lows[a] and samples[lows[a][-1]].opening_mm[a] >= value:
                        lows[a].pop()
                    lows[a].append(k)
            for queue in (*highs, *lows):
                while queue[0] < i:
                    queue.popleft()
            self._last[i] = k
            at = samples[i].opening_mm
            self._drift[i] = max(max(samples[highs[a][0]].opening_mm[a] - at[a],
                                     at[a] - samples[lows[a][0]].opening_mm[a]) for a in (0, 1))

    def span_s(self, i: int) -> float:
        return self._samples[self._last[i]].time_s - self._samples[i].time_s

    def holding(self, i: int) -> bool:
        return self._gaps[self._last[i] + 1] == self._gaps[i]

    def drift_mm(self, i: int) -> float:
        return self._drift[i]

    def slip_mm(self, i: int) -> float:
        end, at = self._samples[self._last[i]].slip_mm, self._samples[i].slip_mm
        return max(end[a] - at[a] for a in (0, 1))


def _stable_ticks(samples: Sequence[WorldSample], criteria: GraspCriteria) -> Iterator[int]:
    """Each tick that ends a whole window (as the loop's watch keeps one) of held, touched, settled ticks over
    which the slip grew by less than `SETTLED_SLIP_FRACTION` of the limit."""
    window: deque[WorldSample] = deque()
    settled_slip = SETTLED_SLIP_FRACTION * criteria.no_slip_mm
    for i, now in enumerate(samples):
        if not _holding(now):
            window.clear()
            continue
        window.append(now)
        while len(window) > 1 and window[1].time_s <= now.time_s - criteria.steady_window_s:
            window.popleft()
        first = window[0]
        if now.time_s - first.time_s < criteria.steady_window_s - 1e-9:
            continue
        if all(
            max(s.opening_mm[a] for s in window) - min(s.opening_mm[a] for s in window) <= criteria.steady_tolerance_mm
            and now.slip_mm[a] - first.slip_mm[a] < settled_slip
            for a in (0, 1)
        ):
            yield i


def _holding(sample: WorldSample) -> bool:
    return sample.held and not sample.dropped and all(sample.in_contact)


def _why_never_stable(samples: Sequence[WorldSample], criteria: GraspCriteria, loop: LoopView) -> str:
    last = samples[-1]
    if not any(s.held for s in samples):
        what = "the grip never carried the object's weight"
    elif not all(last.in_contact):
        what = f"agent {last.in_contact.index(False) + 1} not touching at the end"
    elif not last.held:
        what = "not held at the end"
    else:
        what = f"the openings or the slip never settled for {criteria.steady_window_s:g} s"
    return f"{what} (loop: {loop.outcome})"
