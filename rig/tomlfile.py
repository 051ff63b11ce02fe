"""Reading a TOML file the rig works from (config, calibration, trial protocol), with one-line errors."""

from __future__ import annotations

import tomllib
from pathlib import Path


def read_toml(path, error: type[Exception], missing: str) -> dict:
    """The tables of the TOML file ``path``.

    Parameters
    ----------
    path : str or Path
    error : exception class
        Raised, with one line naming the file, for a missing or unreadable file, text that is not UTF-8,
        or text that is not TOML.
    missing : str
        What to say when there is no such file (after ``path:``), e.g. how to make one.
    """
    source = str(path)
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise error(f"{source}: {missing}") from None
    except OSError as exc:
        raise error(f"{source}: cannot read ({exc.strerror or exc})") from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise error(f"{source}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML ({exc})") from None
