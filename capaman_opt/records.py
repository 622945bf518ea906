"""Compatibility alias: the module moved to ``capaman_opt.io.records``."""

from capaman_opt.io.records import *  # noqa: F403
