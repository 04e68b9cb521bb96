"""Where gripkit talks to a person: stderr, through `logging`, configured once by the CLI.

Results go to stdout (tables, `--json`, file names) so they can be piped; everything else (warnings, notes,
progress bars) goes to stderr, and live displays only when stderr is a terminal, so `collect > log` gets no
control codes. Library code only calls `log.warning` / `note(log, ...)`; how it shows is decided here.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

NOTE = 25
"""Between INFO and WARNING: something a user should see by default but that is not a problem (which weights
ran, where a file went); `--quiet` hides it."""
logging.addLevelName(NOTE, "NOTE")

LOGGER = "gripkit"
LOG_FILE_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def note(log: logging.Logger, message: str, *args: Any) -> None:
    """Log at the NOTE level: shown by default as `gripkit: note: …`."""
    log.log(NOTE, message, *args)


_quiet = False
"""`gripkit --quiet` (set by `configure_logging`): only warnings and errors on stderr, so no live display either."""


def quiet_asked() -> bool:
    """Whether `gripkit --quiet` was given: a command's own status lines stay off stderr too."""
    return _quiet


def live_display(quiet: bool = False) -> bool:
    """Whether a live display (progress bars) may draw: only on a terminal, and not when asked to be quiet (by the
    command's own option, or by `gripkit --quiet`)."""
    return not (quiet or _quiet) and sys.stderr.isatty()


def stderr_console():  # noqa: ANN201 - rich.console.Console, imported here so `gripkit --help` stays light
    """The console every live display draws on: stderr, so stdout keeps only results."""
    from rich.console import Console

    return Console(stderr=True)


def printable_line(text: object) -> str:
    """`text` as one line a terminal shows as it is: runs of whitespace become one space, and every other control
    character (an ESC that would start a terminal escape sequence, a NUL, a C1 code, a bidi override) is written
    as its escape. Paths and names in messages come from the user's files and folders; none of their bytes may
    drive the terminal. Every `gripkit: error:` and `gripkit: warning:` line goes through here."""
    return " ".join("".join(map(_escaped, word)) for word in str(text).split())


_BIDI_CONTROLS = frozenset(range(0x202A, 0x202F)) | frozenset(range(0x2066, 0x206A)) | {0x200E, 0x200F}


def _escaped(character: str) -> str:
    code = ord(character)
    if code >= 32 and not 127 <= code < 160 and code not in _BIDI_CONTROLS:
        return character
    return f"\\x{code:02x}" if code < 256 else f"\\u{code:04x}"


class OneLine(logging.Formatter):
    """`gripkit: warning: …` on one line, like gripkit's errors (a record may carry a multi-line message)."""

    def format(self, record: logging.LogRecord) -> str:
        return f"gripkit: {record.levelname.lower()}: {printable_line(record.getMessage())}"


class _WithSettings(logging.Formatter):
    """A record may name settings (`log.warning(..., extra={"settings": (...)})`, each word for word, as an error's
    `settings`): `words` writes them into the line this handler prints, as the caller of `configure_logging`
    spells them (the CLI adds each one's flag), so the library's log lines, like its errors, speak of settings
    only. The record itself is left as the library wrote it (other handlers and tests read it)."""

    def __init__(self, inner: logging.Formatter, words: Callable[[str, tuple[str, ...]], str]) -> None:
        super().__init__()
        self.inner, self.words = inner, words

    def format(self, record: logging.LogRecord) -> str:
        settings = getattr(record, "settings", ())
        if settings:
            line = self.words(record.getMessage(), tuple(settings))
            record = logging.makeLogRecord({**record.__dict__, "msg": line, "args": ()})
        return self.inner.format(record)


class _Stderr(logging.StreamHandler):
    """Writes to `sys.stderr` as it is when a record comes (tests and pytest swap it), not as it was."""

    @property  # type: ignore[override]
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:  # noqa: ANN001
        pass


def _terminal_handler() -> logging.Handler:
    """On a terminal, lines go through rich's console so they print above a live progress bar, not into it."""
    from rich.logging import RichHandler

    return RichHandler(console=stderr_console(), show_time=False, show_level=False, show_path=False, markup=False,
                       rich_tracebacks=False, highlighter=None)


def configure_logging(*, verbose: int = 0, quiet: bool = False, log_file: Path | None = None,
                      words: Callable[[str, tuple[str, ...]], str] | None = None) -> None:
    """gripkit's logger: NOTE and up on stderr by default, INFO with -v, DEBUG with -vv, warnings only with
    --quiet (a safety warning is never hidden; no progress bar either); `log_file` gets everything from DEBUG
    up with timestamps, appended (never overwritten). `words(line, settings)` writes the settings a record names
    into the lines printed (`_WithSettings`); None leaves them as the library wrote them."""
    global _quiet
    _quiet = quiet
    logger = logging.getLogger(LOGGER)
    for handler in [h for h in logger.handlers if getattr(h, "_gripkit", False)]:
        logger.removeHandler(handler)
        handler.close()
    level = logging.WARNING if quiet else {0: NOTE, 1: logging.INFO}.get(verbose, logging.DEBUG)
    stderr = _terminal_handler() if sys.stderr.isatty() else _Stderr()
    stderr.setFormatter(OneLine() if words is None else _WithSettings(OneLine(), words))
    stderr.setLevel(level)
    handlers = [stderr]
    if log_file is not None:
        from gripkit.errors import UsageError

        if log_file.is_dir():
            raise UsageError(f"the log file {log_file} is a folder, not a file", settings=("the log file",))
        if not log_file.parent.is_dir():
            raise UsageError(f"the log file {log_file}: folder {log_file.parent} does not exist",
                             settings=("the log file",))
        try:
            file_handler: logging.Handler = logging.FileHandler(log_file, mode="a", encoding="utf-8")
        except OSError as exc:
            raise UsageError(f"the log file {log_file}: {exc.strerror or exc}", settings=("the log file",)) from None
        file_format = logging.Formatter(LOG_FILE_FORMAT)
        file_handler.setFormatter(file_format if words is None else _WithSettings(file_format, words))
        file_handler.setLevel(logging.DEBUG)
        handlers.append(file_handler)
    for handler in handlers:
        handler._gripkit = True  # type: ignore[attr-defined] - ours to replace on the next configure
        logger.addHandler(handler)
    logger.setLevel(min(h.level for h in handlers))
    logger.propagate = False
