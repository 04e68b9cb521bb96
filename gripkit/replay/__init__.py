"""Look back at a recorded trial: summarise it, run a controller over its frames, replay it on a rig.

Each piece is callable from Python exactly as `gripkit replay` calls it; `gripkit.figures.trial` draws them on one
time axis. Everything callers use is importable from here.
"""

from gripkit.replay.frames import AGENTS, TrialFrame, frame_targets_mm, trial_frames
from gripkit.replay.on_rig import REPLAY_FILE, check_replay_out_dir, check_replayable_on_rig, replay_on_rig
from gripkit.replay.predictions import TrialPredictions, bundle_agent_order, predict_over_trial
from gripkit.replay.rig_result import ReplayedFrame, ReplayProgress, RigReplayResult
from gripkit.replay.summary import SubTrialSummary, replay_summary

__all__ = [
    "AGENTS",
    "REPLAY_FILE",
    "ReplayProgress",
    "ReplayedFrame",
    "RigReplayResult",
    "SubTrialSummary",
    "TrialFrame",
    "TrialPredictions",
    "bundle_agent_order",
    "check_replay_out_dir",
    "check_replayable_on_rig",
    "frame_targets_mm",
    "predict_over_trial",
    "replay_on_rig",
    "replay_summary",
    "trial_frames",
]
