"""Compatibility alias: the module moved to ``capaman_opt.io.problem_file``."""

from capaman_opt.io.problem_file import *  # noqa: F403
