"""Limits in use, always visible: each report entry says where its bound came from."""

from __future__ import annotations

import json
from pathlib import Path

from testdata import RECORDS

from capaman_opt.cli import main


def test_partial_limits_keep_the_structural_ones_at_their_defaults(tmp_path: Path) -> None:
    rec = RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2"
    p = tmp_path / "p.toml"
    p.write_text(
        f'name = "partial"\n[quake]\nrecords = ["{rec}"]\naxes = "x"\nlength_scale = 0.1\nsearch = false\n'
        'record_window_s = [0.0, 8.0]\n[limits]\ntorque_Nm = 2.0\nspeed_degps = 360\nstroke_m = 0.04\n'
    )
    assert main(["quake", "check", "--problem", str(p), "--out", str(tmp_path / "o")]) in (0, 3)
    lim = json.loads((tmp_path / "o" / "report.json").read_text())["limits"]
    assert lim["torque"]["source"] == "problem" and lim["stroke"]["source"] == "problem"
    # the cone was not in [limits]: still checked, at 30 deg, and said to be the default
    assert lim["cone"]["checked"] and abs(lim["cone"]["limit"] - 30.0) < 1e-12 and lim["cone"]["source"] == "default"
    assert lim["dk_margin"]["source"] == "default" and lim["ik"]["source"] == "default"


def test_without_limits_every_bound_is_a_default(tmp_path: Path) -> None:
    rec = RECORDS / "RSN6_IMPVALL.I_I-ELC180.AT2"
    out = tmp_path / "o"
    main(["quake", "check", str(rec), "--axes", "x", "--length-scale", "0.1", "--no-search",
          "--record-window", "0,8", "--out", str(out)])  # fmt: skip
    lim = json.loads((out / "report.json").read_text())["limits"]
    assert {v["source"] for v in lim.values() if v.get("checked")} == {"default"}
