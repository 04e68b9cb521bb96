"""Collect's operator loop, on the simulated rig standing in for hardware: after each trial keep it, discard it
(kept on disk, marked "discarded", with its note) or record it again, and stop between trials; `--trials N` counts
the trials kept. The terminal prompt itself is driven through a real pseudo-terminal."""

from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from gripkit.collect.session import CollectionRequest, Review, Verdict, run_collection
from gripkit.commands._review import parse_verdict
from gripkit.dataset import DISCARDED, DatasetWriter, open_dataset
from gripkit.dataset.pack import pack_dataset
from gripkit.dataset.validate import check_dataset
from gripkit.errors import DataError
from gripkit.export.episodes import episodes
from gripkit.sim.rig import build_sim_rig
from gripkit.train.data import open_sources
from tests.dataset_builder import RIG, small_protocol, write_trial


@dataclass
class Script:
    """The operator's answers, in order; what was asked is kept."""

    verdicts: list[Review]
    go: list[bool] = field(default_factory=list)
    asked: list[str] = field(default_factory=list)

    def verdict(self, trial: str) -> Review:
        self.asked.append(f"verdict {trial}")
        return self.verdicts.pop(0)

    def go_on(self, next_trial: str) -> bool:
        self.asked.append(f"go on {next_trial}")
        return self.go.pop(0) if self.go else True


def collect(out: Path, trials: int, review: Script | None, *, resume: bool = False):
    """Trials of the routine with 5 planned pairs a sub-trial (what is judged is the trial, not its length)."""
    protocol = small_protocol(out.parent).source
    rig = build_sim_rig("wood_block", seed=1)
    try:
        request = CollectionRequest(material="wood", out=out, trials=trials, seed=7, resume=resume,
                                    protocol_path=Path(protocol))
        return run_collection(rig, request, place_object=rig.place_object, review=review)
    finally:
        rig.close()


def trial_json(out: Path, name: str) -> dict:
    return json.loads((out / name / "trial.json").read_text())


def test_discard_and_redo_keep_everything_on_disk_and_trials_counts_the_kept(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    script = Script([Review(Verdict.DISCARD, "the block slid"), Review(Verdict.REDO, "bumped the table"),
                     Review(Verdict.KEEP), Review(Verdict.KEEP, "  a good  grip ")])
    result = collect(out, 2, script)
    assert result.trials == ["trial_001", "trial_002", "trial_003", "trial_004"] and not result.stopped
    assert script.asked == ["verdict trial_001", "go on trial_002", "verdict trial_002", "go on trial_003",
                            "verdict trial_003", "go on trial_004", "verdict trial_004"]  # 2 kept: no more asked
    trials = {name: trial_json(out, name) for name in result.trials}
    assert [(t["status"], t["note"]) for t in trials.values()] == [
        (DISCARDED, "the block slid"), (DISCARDED, "bumped the table"), ("complete", None), ("complete", "a good grip")]
    redone, again = trials["trial_002"], trials["trial_003"]
    for key in ("initial_width_mm", "slip_opening_mm", "first_active_agent"):
        assert redone[key] == again[key], key  # redo: the same trial recorded again
    assert trials["trial_001"]["initial_width_mm"] != redone["initial_width_mm"]  # discard: the next is drawn afresh
    # a discarded trial does not count in the alternation: the first kept trial starts with agent 1, the next with 2
    assert [t["first_active_agent"] for t in trials.values()] == [1, 1, 1, 2]
    for name in ("trial_001", "trial_002"):
        assert all(sub["status"] == "complete" for sub in trials[name]["sub_trials"])  # the recording itself is whole
        assert sorted(p.name for p in (out / name).glob("sub_*")) and (out / name / "reference_1.png").exists()
    index = json.loads((out / "dataset.json").read_text())["trials"]
    assert [(t["name"], t["status"]) for t in index] == [(n, trials[n]["status"]) for n in result.trials]
    report = check_dataset(out)
    assert not report.problems, report.problems
    assert open_dataset(out).info()["materials"]["wood"] == {"in_progress": 0, "complete": 2, "interrupted": 0,
                                                             DISCARDED: 2}
    # what is learned from or handed on leaves the discarded trials out: training's reader, the pack, the export
    _, subs = open_sources([out])
    assert {s.trial for s in subs} == {"trial_003", "trial_004"}
    pack = pack_dataset(out, tmp_path / "ds.h5")
    _, packed = open_sources([pack])
    assert {s.trial for s in packed} == {"trial_003", "trial_004"}
    assert {e.trial.name for e in episodes(open_dataset(out))} == {"trial_003", "trial_004"}


def test_stopping_between_trials_keeps_what_was_recorded_and_resume_records_the_rest(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    first = collect(out, 3, Script([Review(Verdict.KEEP), Review(Verdict.DISCARD)], go=[True, False]))
    assert first.trials == ["trial_001", "trial_002"] and first.stopped
    assert [trial_json(out, n)["status"] for n in first.trials] == ["complete", DISCARDED]
    # --resume --trials 2 means two more kept trials; the alternation resumes from the last kept one (agent 1)
    second = collect(out, 2, None, resume=True)
    assert second.trials == ["trial_003", "trial_004"]
    assert [trial_json(out, n)["first_active_agent"] for n in second.trials] == [2, 1]
    assert not check_dataset(out).problems


def test_a_trial_file_without_a_note_still_reads_and_only_the_trial_just_finished_can_be_judged(
    tmp_path: Path,
) -> None:
    """trial.json written before the note existed has none: readers take it as None. The writer refuses to
    discard anything but the complete trial it just finished (an older trial, an unknown name)."""
    writer = DatasetWriter.create(tmp_path / "ds", rig=RIG, protocol=small_protocol(tmp_path, pairs=3))
    first = write_trial(writer, "wood", seed=1)
    second = write_trial(writer, "wood", seed=2)
    with pytest.raises(DataError, match="only the complete trial just finished"):
        writer.judge_trial(first, discarded=True)
    judged = writer.judge_trial(second, discarded=True, note="line one\nline two")
    assert judged.note == "line one line two"  # one line
    with pytest.raises(DataError, match="only the complete trial just finished"):
        writer.judge_trial(second, discarded=False)  # judged once
    writer.close()
    path = tmp_path / "ds" / first / "trial.json"
    data = json.loads(path.read_text())
    del data["note"]
    path.write_text(json.dumps(data))
    from gripkit.dataset.recovery import read_trial_record

    assert read_trial_record(path.parent).note is None
    assert not check_dataset(tmp_path / "ds").problems


@pytest.mark.parametrize("line, verdict, note", [
    ("", Verdict.KEEP, None), ("k", Verdict.KEEP, None), ("K fine", Verdict.KEEP, "fine"),
    ("d the block slid", Verdict.DISCARD, "the block slid"), ("redo  bumped   it", Verdict.REDO, "bumped it"),
])
def test_answers_are_a_letter_and_an_optional_note(line: str, verdict: Verdict, note: str | None) -> None:
    assert parse_verdict(line) == Review(verdict, note)


@pytest.mark.parametrize("line", ["x", "the block slid", "q"])
def test_anything_else_is_asked_again(line: str) -> None:
    assert parse_verdict(line) is None


# ---- the prompt on a real terminal ---------------------------------------------------------------------------

OPERATOR = """
import sys
from pathlib import Path
from gripkit.collect.session import CollectionRequest, run_collection
from gripkit.commands._collect_progress import CollectProgress
from gripkit.commands.collect import _Operator
from gripkit.sim.rig import build_sim_rig

rig = build_sim_rig("wood_block", seed=1)  # standing in for the real rig `collect` builds the operator for
try:
    with CollectProgress(trials=3, sub_trials=4, pairs_per_sub_trial=25, quiet=False) as status:
        result = run_collection(rig, CollectionRequest(material="wood", out=Path(sys.argv[1]), trials=3, seed=7),
                                progress=status.update, place_object=rig.place_object, review=_Operator(status))
finally:
    rig.close()
print("RESULT", " ".join(result.trials), result.stopped, flush=True)
"""


class Terminal:
    """A child process on a pseudo-terminal (stdin and stderr); `expect` waits for text, `type` answers."""

    def __init__(self, args: list[str], stdout: Path) -> None:
        self.leader, follower = pty.openpty()
        with stdout.open("wb") as out:
            self.proc = subprocess.Popen(args, stdin=follower, stdout=out, stderr=follower,
                                         env={**os.environ, "TERM": "xterm"})
        os.close(follower)
        self.seen = b""

    def expect(self, text: str, timeout_s: float = 120) -> None:
        deadline = time.monotonic() + timeout_s
        while text.encode() not in self.seen:
            assert time.monotonic() < deadline and self.proc.poll() is None, self.seen.decode(errors="replace")
            ready, _, _ = select.select([self.leader], [], [], 0.2)
            if ready:
                try:
                    self.seen += os.read(self.leader, 65536)
                except OSError:
                    break
        self.seen = self.seen[self.seen.index(text.encode()) + len(text):]

    def type(self, line: str) -> None:
        os.write(self.leader, (line + "\n").encode())

    def drain(self) -> str:
        """Everything the child writes until it exits."""
        while True:
            ready, _, _ = select.select([self.leader], [], [], 0.2)
            if ready:
                try:
                    chunk = os.read(self.leader, 65536)
                except OSError:  # the child closed its end
                    break
                if not chunk:
                    break
                self.seen += chunk
            elif self.proc.poll() is not None:
                break
        return self.seen.decode(errors="replace")

    def close(self) -> int:
        code = self.proc.wait(timeout=120)
        os.close(self.leader)
        return code


def test_the_operator_answers_at_a_terminal(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    terminal = Terminal([sys.executable, "-c", OPERATOR, str(out)], tmp_path / "stdout.txt")
    try:
        terminal.expect("trial_001 recorded: Enter or k keeps it, d discards it")
        terminal.type("maybe")  # not an answer: asked again
        terminal.expect("answer k, d or r")
        terminal.type("d the block slid out")
        terminal.expect("ready for trial_002? Enter starts it, q stops here")
        terminal.type("")
        terminal.expect("trial 2 of 4")  # the bars are back, one trial longer: the discarded one is made up for
        terminal.expect("trial_002 recorded")
        terminal.type("")  # Enter keeps it
        terminal.expect("ready for trial_003?")
        terminal.type("q")
    finally:
        code = terminal.close()
    assert code == 0
    stdout = (tmp_path / "stdout.txt").read_text()
    assert stdout == "RESULT trial_001 trial_002 True\n"  # no prompt among the results
    assert [(trial_json(out, n)["status"], trial_json(out, n)["note"]) for n in ("trial_001", "trial_002")] == [
        (DISCARDED, "the block slid out"), ("complete", None)]


def test_closing_stdin_keeps_the_last_trial_and_stops(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    proc = subprocess.run([sys.executable, "-c", OPERATOR, str(out)],
                          input="", capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "RESULT trial_001 True\n"
    assert "no answer (stdin closed): trial_001 is kept" in proc.stderr
    assert trial_json(out, "trial_001")["status"] == "complete"


def test_collect_on_the_simulated_rig_asks_nothing_even_at_a_terminal(tmp_path: Path) -> None:
    terminal = Terminal([sys.executable, "-m", "gripkit", "collect", "--sim", "--material", "wood", "--trials", "2",
                         "--seed", "3", "--out", str(tmp_path / "ds")], tmp_path / "stdout.txt")
    seen = terminal.drain()
    assert terminal.close() == 0
    assert "sub-trial" in seen and "recorded:" not in seen and "ready for" not in seen  # bars drawn, nothing asked
    assert [t.status for t in open_dataset(tmp_path / "ds").trials()] == ["complete", "complete"]
