"""How long the live view watches a rig (`gripkit.view.live.watch_rig`'s `duration_s`), as a spec in a module that
imports only the spec module and the loop's light defaults (`view.live` loads numpy): the CLI builds `view`'s
option from it for `--help`."""

from gripkit.control.defaults import MAX_HOLD_S
from gripkit.params import Param

WATCH_DURATION = Param(float, "duration_s", None, "Stop after this many seconds of the rig's clock (default: until "
                       "stopped, Ctrl-C).", "s", low=0, high=MAX_HOLD_S, low_open=True, optional=True)
"""None: watch until stopped. At most a day, as long as a hold may last."""
