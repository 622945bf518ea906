"""One progress line for the verbs' long steps: rewritten in place on a terminal, plain lines otherwise.

``ProgressLine(stream)`` takes either an IPOPT iteration dict (``{"phase", "iter",
"objective", "inf_pr"}``, what ``nlp.NLP.solve`` reports: ``optimise``, ``quake fit``)
or a ready text with :meth:`ProgressLine.show`:

- on a terminal the line is rewritten (``\\r``) at most ``interval_tty_s`` apart, and a
  phase ends with a newline, so the last state of each phase stays on screen;
- on anything else (a log file, CI) there are no carriage returns: a phase's last
  state is written once as a plain line when the phase ends, and a phase that lasts
  writes a line every ``interval_s`` meanwhile, so a long run is never silent.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TextIO


def ipopt_text(info: dict) -> str:
    """The text of an IPOPT iteration dict."""
    return f"  {info['phase']}: iter {info['iter']:4d}  objective {info['objective']: .6e}  inf_pr {info['inf_pr']:.1e}"


class ProgressLine:
    """Progress on one line of ``stream`` (see the module notes).

    Parameters
    ----------
    stream : where to write (e.g. ``sys.stderr``).
    interval_s : least time between plain lines within a phase (not a terminal).
    interval_tty_s : least time between rewrites of the terminal line.
    clock : the time source (tests pass their own).
    """

    def __init__(
        self,
        stream: TextIO,
        interval_s: float = 5.0,
        interval_tty_s: float = 0.1,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.stream = stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.interval_s, self.interval_tty_s, self.clock = interval_s, interval_tty_s, clock
        self.width = 0
        self.phase: str | None = None
        self.last = ""
        self.pending = False  # ``last`` not written yet
        self.t_out = -float("inf")

    def __call__(self, info: dict) -> None:
        """Show an IPOPT iteration dict (``{"phase", "iter", "objective", "inf_pr"}``)."""
        self.show(str(info["phase"]), ipopt_text(info))

    def show(self, phase: str, text: str, *, final: bool = False) -> None:
        """Show ``text`` as the state of ``phase``; ``final`` writes it now and ends the phase."""
        now = self.clock()
        if phase != self.phase:
            if self.phase is not None:
                self._end_line()
            # a terminal shows a phase at once; a log hears of it when it ends or lasts
            self.t_out = -float("inf") if self.tty else now
        self.phase, self.last, self.pending = phase, text, True
        if final or now - self.t_out >= (self.interval_tty_s if self.tty else self.interval_s):
            self._write(text)
            self.t_out = now
        if final:
            self._end_line()

    def _write(self, text: str) -> None:
        if self.tty:
            self.stream.write("\r" + text.ljust(self.width))
            self.width = len(text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
        self.pending = False

    def _end_line(self) -> None:
        if self.pending:
            self._write(self.last)
        if self.tty and self.width:
            self.stream.write("\n")
            self.stream.flush()
        self.width = 0
        self.last = ""
        self.pending = False
        self.phase = None
        self.t_out = -float("inf")

    def close(self) -> None:
        """End the line (writes the last state when it was not written yet)."""
        self._end_line()
