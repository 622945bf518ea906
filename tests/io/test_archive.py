"""Records read from inside a zip, named as paths, without extracting: the same samples as the file."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest
from testdata import ROOT

from capaman_opt.errors import InputError
from capaman_opt.io import archive
from capaman_opt.io.catalogue import file_hash
from capaman_opt.io.records import read_record

REC = ROOT / "tests" / "data" / "peer_download" / "RSN1_HELENA.A_A-HMC180.AT2"


@pytest.fixture
def zipped(tmp_path: Path) -> Path:
    z = tmp_path / "download.zip"
    with zipfile.ZipFile(z, "w", compression=zipfile.ZIP_DEFLATED) as f:
        f.write(REC, f"PEERNGARecords_Unscaled/{REC.name}")
    return z


def test_a_member_reads_as_the_file_it_was(zipped: Path) -> None:
    member = zipped / "PEERNGARecords_Unscaled" / REC.name
    a, b = read_record(member)[0], read_record(REC)[0]
    assert a.accel.tobytes() == b.accel.tobytes() and a.dt == b.dt and a.component == b.component
    assert archive.members(zipped) == [str(member)]
    assert file_hash(str(member)) == file_hash(str(REC))  # the row key of a set does not depend on the zip


def test_a_missing_member_is_named(zipped: Path) -> None:
    with pytest.raises(InputError, match="nope.AT2: file not found"):
        read_record(zipped / "nope.AT2")
    assert file_hash(str(zipped / "nope.AT2")) == "missing"
    assert archive.split(zipped) is None and archive.split(REC) is None
