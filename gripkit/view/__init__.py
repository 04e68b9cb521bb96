"""The live view: both sensors, their difference from the no-contact reference, the openings and the frame rate,
streamed to the rerun viewer (the `view` extra) off the control thread.

Only `rerun_log.py` imports rerun; everything else here is numpy and threads, so a rig runs without the extra.
"""
