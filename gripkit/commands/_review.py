"""`collect`'s operator loop on a real rig: after each trial keep it, discard it or record it again, with an
optional one-line note; before each further trial, Enter to go on or q to stop. Prompts go to stderr (stdout keeps
the summary), answers come from stdin, which must be a terminal (`collect` asks nothing otherwise)."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, nullcontext

from gripkit.collect.session import Review, Verdict

ANSWERS = {"": Verdict.KEEP, "k": Verdict.KEEP, "keep": Verdict.KEEP, "d": Verdict.DISCARD,
           "discard": Verdict.DISCARD, "r": Verdict.REDO, "redo": Verdict.REDO}
STOP = ("q", "quit", "stop")


def parse_verdict(line: str) -> Review | None:
    """"d the block slid" -> discard with that note; "" or "k" -> keep; None for anything else."""
    word, _, rest = line.strip().partition(" ")
    verdict = ANSWERS.get(word.lower())
    if verdict is None:
        return None
    return Review(verdict, " ".join(rest.split()) or None)


class TerminalReview:
    """The operator at the terminal. `ask` reads one answer (input), `say` writes one line (stderr), `pause`
    hides the progress bars while a question is on screen."""

    def __init__(self, *, ask: Callable[[str], str] | None = None, say: Callable[[str], None] | None = None,
                 pause: Callable[[], AbstractContextManager[object]] = nullcontext) -> None:
        self._ask = ask or _read_line
        self._say = say or _to_stderr
        self._pause = pause
        self._closed = False
        """stdin ended (Ctrl-D): the last trial is kept and the session stops."""

    def verdict(self, trial: str) -> Review:
        with self._pause():
            self._say(f"gripkit: {trial} recorded: Enter or k keeps it, d discards it (it stays on disk, marked "
                      f"discarded), r records it again; a note may follow the letter (d the block slid)")
            for answer in self._answers():
                said = parse_verdict(answer)
                if said is not None:
                    return said
                self._say("gripkit: answer k, d or r, then a note if you like (an empty line keeps the trial)")
        self._say(f"gripkit: no answer (stdin closed): {trial} is kept")
        return Review()

    def go_on(self, next_trial: str) -> bool:
        if self._closed:
            return False
        with self._pause():
            self._say(f"gripkit: ready for {next_trial}? Enter starts it, q stops here")
            for answer in self._answers():
                if answer.strip().lower() in STOP:
                    return False
                if not answer.strip():
                    return True
                self._say("gripkit: press Enter to start the next trial, or q to stop")
        return False

    def _answers(self) -> Iterator[str]:
        while not self._closed:
            try:
                yield self._ask("> ")
            except EOFError:
                self._closed = True


def _read_line(prompt: str) -> str:
    """One answer from stdin, the prompt on stderr (`input` would print it on stdout, among the results)."""
    sys.stderr.write(prompt)
    sys.stderr.flush()
    line = sys.stdin.readline()
    if not line:
        raise EOFError
    return line.rstrip("\r\n")


def _to_stderr(line: str) -> None:
    sys.stderr.write(line + "\n")
    sys.stderr.flush()
