"""Typed parameter specs: a parameter's name, type, unit, default, range or choices and help, declared once.

A group of parameters is a frozen dataclass whose fields are declared with `param(...)`; `specs(Group)` lists
them. The same spec checks a TOML table (`read_table`: unknown keys refused, one line naming the file and the
field) and a command-line value (`check_flag`: the same words, naming the flag), and builds the typer option
(`option`), so a default or a range is never written twice. Stdlib only, and typer only when an option is
built: `gripkit --help` imports this module (docs/parameters.md weighs it against pydantic).
"""

from __future__ import annotations

import math
import typing
from dataclasses import MISSING, dataclass, field, fields, replace
from difflib import get_close_matches
from functools import cache
from typing import Any

from gripkit.errors import ConfigError, UsageError


class _Required:
    """The default of a parameter a TOML table must give."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


@dataclass(frozen=True)
class Param:
    """One parameter: what it accepts (type, range or choices) and what it means (help, unit, default)."""

    kind: type = float
    """int, float, bool or str; an int refuses fractions, a float takes whole numbers too."""
    name: str = ""
    default: Any = REQUIRED
    help: str = ""
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    """`low` itself is refused (a time-out of 0 s never waits)."""
    even: bool = False
    choices: tuple[str, ...] = ()
    optional: bool = False
    """None is a value (the key may be absent; the help says what None means)."""

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    @property
    def flag(self) -> str:
        return flag(self.name)

    def describe(self) -> str:
        """What the parameter accepts, in the words of every refusal: "a whole number in 1..247"."""
        if self.choices:
            return "one of " + ", ".join(self.choices)
        if self.kind is bool:
            return "true or false"
        if self.kind is str:
            return "a text"
        noun = ("an even whole number" if self.even else "a whole number") if self.kind is int else "a number"
        unit = f" {self.unit}" if self.unit else ""
        if self.low is not None and self.high is not None:
            if self.low_open:
                return f"{noun} > {_show(self.low)} and <= {_show(self.high)}{unit}"
            return f"{noun} in {_show(self.low)}..{_show(self.high)}{unit}"
        if self.low is not None:
            return f"{noun} {'>' if self.low_open else '>='} {_show(self.low)}{unit}"
        if self.high is not None:
            return f"{noun} <= {_show(self.high)}{unit}"
        return noun + unit

    def accepts(self, value: Any) -> bool:
        if value is None:
            return self.optional
        if self.kind is bool:
            return isinstance(value, bool)
        if self.kind is str:
            return isinstance(value, str) and value.strip() != "" and (not self.choices or value in self.choices)
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if self.kind is int and not isinstance(value, int):
            return False
        if not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        if self.high is not None and value > self.high:
            return False
        return not (self.even and value % 2)

    def refusal(self, where: str, value: Any) -> str:
        """The one wording of a refused value: "WHERE must be WHAT, got VALUE"."""
        return f"{where} must be {self.describe()}, got {_short(value)}"

    def check(self, value: Any, where: str, error: type[Exception] = UsageError) -> Any:
        """`value` if accepted (a float parameter's as float), else `error` in the one wording."""
        if not self.accepts(value):
            raise error(self.refusal(where, value))
        return float(value) if self.kind is float and value is not None else value

    def show_default(self) -> str:
        if self.required or self.default is None:
            return ""
        if self.kind is bool:
            return "on" if self.default else "off"
        return _show(self.default) if self.kind in (int, float) else str(self.default)

    def option_help(self) -> str:
        """The help of its command-line option: the text, what it accepts, the default."""
        accepts = "" if self.kind in (bool, str) and not self.choices else f" ({self.describe()})"
        shown = self.show_default()
        return self.help + accepts + (f" Default: {shown}." if shown else "")


def param(default: Any = REQUIRED, help: str = "", **rule: Any) -> Any:  # noqa: A002 - the declaration's word
    """A field of a parameter group (a frozen dataclass): its default and its rule; the type is the annotation."""
    extra = rule.pop("meta", {})
    spec = Param(default=default, help=help, **rule)
    if default is REQUIRED:
        return field(metadata={"param": spec, **extra})
    return field(default=default, metadata={"param": spec, **extra})


SEED_HIGH = 2**32 - 1
"""numpy's seeds are 32-bit: every seed is a whole number in 0..SEED_HIGH."""


def seed(help: str, default: int | None = 0) -> Param:  # noqa: A002 - the declaration's word
    """A seed's spec: its help and default (None: drawn at random, then recorded), numpy's range."""
    return Param(int, "seed", default, help, low=0, high=SEED_HIGH, optional=default is None)


def field_of(spec: Param) -> Any:
    """A group's field declared by a spec written elsewhere (in a light module the CLI builds its options from)."""
    if spec.required:
        return field(metadata={"param": spec})
    return field(default=spec.default, metadata={"param": spec})


@cache
def specs(group: type) -> tuple[Param, ...]:
    """Every parameter of `group`, in declaration order, with its name and its type from the annotation."""
    hints = typing.get_type_hints(group)
    out = []
    for item in fields(group):
        spec = item.metadata.get("param")
        if spec is None:
            continue
        kinds = [k for k in typing.get_args(hints[item.name]) if k is not type(None)] or [hints[item.name]]
        kind = kinds[0] if isinstance(kinds[0], type) else str
        if issubclass(kind, str):
            kind = str  # a StrEnum's field reads and writes its text
        default = spec.default if item.default is MISSING else item.default
        out.append(replace(spec, name=item.name, kind=kind, default=default))
    return tuple(out)


def spec_of(group: type, name: str) -> Param:
    return next(s for s in specs(group) if s.name == name)


def flag(name: str) -> str:
    """The command-line option of parameter `name`."""
    return "--" + name.replace("_", "-")


def check_group(instance: Any, where: Any = flag, error: type[Exception] = UsageError) -> None:
    """Every parameter of a group instance accepted; `error` naming `where(name)` (its flag by default)."""
    for spec in specs(type(instance)):
        spec.check(getattr(instance, spec.name), where(spec.name), error)


def check_flag(spec: Param, value: Any, option: str | None = None) -> None:
    """A command-line value against its spec (None: not given); `UsageError` naming the flag."""
    if value is not None:
        spec.check(value, option or spec.flag)


def read_table(
    group: type | tuple[Param, ...], table: dict[str, Any], source: str, prefix: str = "",
    error: type[Exception] = ConfigError, *, extra: tuple[str, ...] = (),
) -> dict[str, Any]:
    """The values a TOML table gives for `group`'s parameters, each checked: an unknown key, a missing required
    one or a refused value is one `error` line naming the file (`source`) and the field (`prefix` + key).
    Keys in `extra` are allowed and left to the caller; absent optional keys are left out."""
    declared = specs(group) if isinstance(group, type) else group
    by_name = {s.name: s for s in declared}
    unknown = next((key for key in table if key not in by_name and key not in extra), None)
    if unknown is not None:
        raise error(unknown_key(source, prefix, unknown, [*by_name, *extra]))
    values: dict[str, Any] = {}
    for name, spec in by_name.items():
        if name not in table:
            if spec.required:
                raise error(f"{source}: missing key {prefix}{name} ({spec.describe()})")
            continue
        values[name] = spec.check(table[name], f"{source}: {prefix}{name}", error)
    return values


def unknown_key(source: str, prefix: str, key: str, allowed: list[str]) -> str:
    """The one wording of an unknown key: the file, the field, a near name, what is allowed."""
    near = get_close_matches(str(key), allowed, n=1)
    hint = f" (did you mean {prefix}{near[0]}?)" if near else ""
    return f"{source}: unknown key {prefix}{_short_key(key)}{hint}; allowed: {', '.join(allowed)}"


def option(spec: Param, *declarations: str, given_default: Any = MISSING, lead: str = "") -> Any:
    """The typer option of `spec`: its flag (or `declarations`), its help with range and default (after `lead`,
    what the command adds: "With --sim: "), its default (or `given_default`, e.g. None where a later layer fills
    the spec's default in). Imports typer."""
    import typer

    default = spec.default if given_default is MISSING else given_default
    if not declarations:
        declarations = (f"{spec.flag}/--no-{spec.flag[2:]}",) if spec.kind is bool else (spec.flag,)
    text = spec.option_help()
    text = lead + text[:1].lower() + text[1:] if lead else text
    return typer.Option(default, *declarations, help=text, show_default=False)


def _show(bound: Any) -> str:
    """A number as typed: 1000000, not 1e+06; 0.5 as 0.5."""
    if isinstance(bound, bool) or not isinstance(bound, int | float):
        return str(bound)
    return str(int(bound)) if float(bound).is_integer() and abs(bound) < 1e15 else f"{bound:g}"


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _short_key(key: Any) -> str:
    text = str(key)
    printable = text.isprintable() and len(text) <= 60
    return text if printable else _short(text)
