"""The console script's entry (``cli.entry``): exit codes, complete output, exit handlers, threads.

``entry`` ends the process without the interpreter's finalisation once ``main`` has returned;
these run it in a real process, since that is the part a test calling ``main`` cannot see.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from testdata import ROOT


def _run(code: str, tmp_path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)


def _entry(argv: list[str], before: str = "") -> str:
    return f"import sys\n{before}\nsys.argv = ['capaman-opt', *{argv!r}]\nfrom capaman_opt.cli import entry\nentry()\n"


def test_a_verb_run_through_entry_gives_what_a_normal_exit_gives(tmp_path: Path) -> None:
    # The same run ended by the interpreter as usual (sys.exit(main())) is the reference.
    prob = str(ROOT / "problems" / "paper_fig4.toml")
    fast = _run(_entry(["simulate", prob, "--out", "fast"]), tmp_path)
    argv = ["simulate", prob, "--out", "usual"]
    usual = _run(f"import sys\nfrom capaman_opt.cli import main\nsys.exit(main({argv!r}))", tmp_path)
    assert fast.returncode == usual.returncode == 0, fast.stderr + usual.stderr
    assert fast.stdout.replace("fast", "usual") == usual.stdout and "wrote" in fast.stdout
    table = (tmp_path / "fast" / "trajectory.csv").read_text()
    assert table and table == (tmp_path / "usual" / "trajectory.csv").read_text()
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("fast", "usual"))
    del a["versions"]["created_utc"], b["versions"]["created_utc"]  # the runs' clocks
    assert json.dumps(a).replace("fast", "usual") == json.dumps(b)


def test_bad_input_through_entry_exits_2_with_the_error(tmp_path: Path) -> None:
    p = _run(_entry(["optimise", str(tmp_path / "missing.toml")]), tmp_path)
    assert p.returncode == 2
    assert "missing.toml" in p.stderr and "Traceback" not in p.stderr


def test_exit_handlers_run_and_buffered_output_is_flushed(tmp_path: Path) -> None:
    # An exit handler registered during the run (as logging's and tempfile's are) still runs,
    # and text left in a block-buffered stdout (a pipe) still arrives.
    before = (
        "import atexit, io\n"
        "sys.stdout = io.TextIOWrapper(sys.stdout.buffer, line_buffering=False)\n"
        "atexit.register(lambda: open('handler-ran', 'w').write('yes'))\n"
        "print('left in the buffer')\n"
    )
    p = _run(_entry(["simulate", str(ROOT / "problems" / "paper_fig4.toml"), "--out", "o"], before), tmp_path)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "handler-ran").read_text() == "yes"
    assert p.stdout.startswith("left in the buffer") and "wrote" in p.stdout


def test_a_live_thread_is_waited_for(tmp_path: Path) -> None:
    # With another (non-daemon) thread alive the interpreter ends as usual: it waits for it.
    before = (
        "import threading, time\n"
        "def late():\n    time.sleep(0.5)\n    open('thread-done', 'w').write('yes')\n"
        "threading.Thread(target=late).start()\n"
    )
    p = _run(_entry(["optimise", str(tmp_path / "missing.toml")], before), tmp_path)
    assert p.returncode == 2
    assert (tmp_path / "thread-done").read_text() == "yes"
