"""`python -m gripkit` and the `gripkit` command (pyproject's entry point).

Stop signals are taken before the CLI's imports (a tenth of a second): a SIGTERM or Ctrl-C that comes while
gripkit starts is then one line and exit 130 like any other stop, not a bare -15 or a traceback.
"""

from gripkit.interrupts import record_stop_signals_early


def main() -> None:
    """Record stop signals, then run the CLI (which raises a recorded one at once, in one line)."""
    record_stop_signals_early()
    from gripkit.cli import main as run_cli

    run_cli()


if __name__ == "__main__":
    main()
