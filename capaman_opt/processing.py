"""Compatibility alias: the module moved to ``capaman_opt.quake.processing``."""

from capaman_opt.quake.processing import *  # noqa: F403
