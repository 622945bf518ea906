"""Compatibility alias: the module moved to ``capaman_opt.quake.fit``."""

from capaman_opt.quake.fit import *  # noqa: F403
