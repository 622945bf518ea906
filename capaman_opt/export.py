"""Compatibility alias: the module moved to ``capaman_opt.io.export``."""

from capaman_opt.io.export import *  # noqa: F403
