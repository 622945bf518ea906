"""Closed-loop playback of crank tables: per-crank PID drives with feed-forward over the forward dynamics.

``play(table, model, settings, limits)`` (``run``) is the core; ``drives`` holds the
settings (gains or bandwidth, feed-forward, servo period, saturation, encoder, delay,
friction, mass errors, gear and rotor); ``loop`` the servo-rate closed loop as CasADi
Functions; ``linear`` the loop linearised at a pose (its stability).
"""

from __future__ import annotations

from capaman_opt.playback.drives import Drive, Friction, Gains, PlaybackSettings, bandwidth_gains
from capaman_opt.playback.run import CrankTable, PlaybackResult, play

__all__ = ["CrankTable", "Drive", "Friction", "Gains", "PlaybackResult", "PlaybackSettings", "bandwidth_gains", "play"]
