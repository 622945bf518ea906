"""Files inside zip archives, named as paths: ``download.zip/RSN1_HELENA.A_A-HMC180.AT2``.

PEER hands a download as a zip; a user should not have to extract it. A path one of whose
parents is a zip file names the member below it (:func:`split`); :func:`read_bytes` reads a
plain file or a member alike, and :func:`members` lists an archive's files. Nothing is
extracted to disk.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path, PurePosixPath


def split(path: str | os.PathLike[str]) -> tuple[Path, str] | None:
    """(archive, member) when ``path`` lies inside a zip file, else None."""
    p = Path(os.fspath(path))
    for parent in [p, *p.parents]:
        if parent.suffix.lower() == ".zip" and parent.is_file():
            if parent == p:
                return None  # the archive itself
            return parent, PurePosixPath(*p.relative_to(parent).parts).as_posix()
    return None


def read_bytes(path: str | os.PathLike[str]) -> bytes:
    """The bytes of a file, or of a zip member named as a path (raises the OSError of a plain read:
    FileNotFoundError for a missing file or member)."""
    inside = split(path)
    if inside is None:
        return Path(os.fspath(path)).read_bytes()
    archive, member = inside
    try:
        with zipfile.ZipFile(archive) as z:
            return z.read(member)
    except KeyError:
        raise FileNotFoundError(f"{archive} holds no {member}") from None
    except zipfile.BadZipFile as e:
        raise OSError(f"{archive} is not a readable zip archive ({e})") from None


def members(archive: str | os.PathLike[str]) -> list[str]:
    """The files of a zip archive as paths (``archive/member``), in the archive's own order."""
    with zipfile.ZipFile(os.fspath(archive)) as z:
        return [str(Path(os.fspath(archive)) / i.filename) for i in z.infolist() if not i.is_dir()]
