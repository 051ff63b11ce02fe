"""The console's access token: made once, kept in ``[rig] state_dir``, asked of every request.

Other users of the PC can reach loopback, so the page wants a token even there. It is made at the first
start (32 random bytes, URL-safe), written 0600 to ``STATE_DIR/console.token`` and read back at every
later start, so a bookmarked URL survives a restart. A request carries it as ``?token=`` (the page then
keeps it in a cookie), as that cookie, or as ``Authorization: Bearer TOKEN``; anything else is refused.
"""

from __future__ import annotations

import hmac
import os
import secrets
from pathlib import Path

from rig.errors import VfishError

#: the token file's name in the state directory
TOKEN_FILE = "console.token"
#: the cookie the page keeps the token in
COOKIE = "vfish_console_token"


class TokenError(VfishError):
    """The token file cannot be made or read; the message names the file."""


def load_or_create(state_dir) -> str:
    """The console's token from ``state_dir/console.token``, made (0600, folder 0700) where there is none.

    A file that is not 0600 or not ours is refused: the token is only worth keeping secret.
    """
    folder = Path(state_dir)
    path = folder / TOKEN_FILE
    try:
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError as exc:
        raise TokenError(f"{folder}: cannot make the state folder ({exc.strerror or exc})") from None
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        return _read(path)
    except OSError as exc:
        raise TokenError(f"{path}: cannot write the console token ({exc.strerror or exc})") from None
    token = secrets.token_urlsafe(32)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    return token


def _read(path: Path) -> str:
    try:
        st = path.stat()
        text = path.read_text("ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise TokenError(f"{path}: cannot read the console token ({getattr(exc, 'strerror', None) or exc})") from None
    if st.st_mode & 0o077:
        raise TokenError(f"{path}: the console token is readable by others (mode {st.st_mode & 0o777:o}); chmod 600 it")
    if st.st_uid != os.getuid():
        raise TokenError(f"{path}: the console token belongs to another user (uid {st.st_uid})")
    token = text.strip()
    if len(token) < 16 or not all(c.isalnum() or c in "-_" for c in token):
        raise TokenError(f"{path}: not a console token (delete it to make a new one)")
    return token


def supplied(query: dict, cookies: dict, headers: dict) -> str | None:
    """The token a request carries: ``?token=``, else the cookie, else ``Authorization: Bearer``."""
    if query.get("token"):
        return query["token"]
    if cookies.get(COOKIE):
        return cookies[COOKIE]
    auth = headers.get("Authorization", "")
    scheme, _, value = auth.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip()
    return None


def matches(given: str | None, token: str) -> bool:
    """Whether ``given`` is ``token`` (a constant-time comparison; None never matches)."""
    if not given:
        return False
    return hmac.compare_digest(given.encode("utf-8", "replace"), token.encode("utf-8"))


def page_url(host: str, port: int, token: str) -> str:
    """The URL the launcher prints: the page with its token."""
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/?token={token}"


def url_for(config) -> str:
    """The page's URL with its token for a rig config (``[console] host, port``, ``[rig] state_dir``)."""
    return page_url(config.console.host, config.console.port, load_or_create(config.rig.resolved_state_dir()))
