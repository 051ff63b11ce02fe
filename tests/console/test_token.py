"""The console's token: made once 0600, read back, refused when others can read it; how a request carries it."""

import os
import stat

import pytest

from console import token as tokens


def test_made_once_0600_and_read_back(tmp_path):
    state = tmp_path / "state" / "vfish"
    first = tokens.load_or_create(state)
    path = state / tokens.TOKEN_FILE
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(state.stat().st_mode) == 0o700
    assert len(first) >= 40 and all(c.isalnum() or c in "-_" for c in first)
    assert tokens.load_or_create(state) == first  # survives a restart
    assert path.read_text() == first + "\n"


def test_two_folders_two_tokens(tmp_path):
    assert tokens.load_or_create(tmp_path / "a") != tokens.load_or_create(tmp_path / "b")


def test_a_token_others_can_read_is_refused(tmp_path):
    tokens.load_or_create(tmp_path)
    os.chmod(tmp_path / tokens.TOKEN_FILE, 0o644)
    with pytest.raises(tokens.TokenError, match=r"console.token: the console token is readable by others \(mode 644\); chmod 600 it"):
        tokens.load_or_create(tmp_path)


def test_a_file_that_is_no_token_is_refused(tmp_path):
    path = tmp_path / tokens.TOKEN_FILE
    path.write_text("not a token!\n")
    os.chmod(path, 0o600)
    with pytest.raises(tokens.TokenError, match=r"console.token: not a console token \(delete it to make a new one\)"):
        tokens.load_or_create(tmp_path)


def test_a_folder_it_cannot_make(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(tokens.TokenError, match=r"file/vfish: cannot make the state folder"):
        tokens.load_or_create(blocker / "vfish")


@pytest.mark.parametrize("query,cookies,headers,expected", [
    ({"token": "q"}, {tokens.COOKIE: "c"}, {"Authorization": "Bearer h"}, "q"),
    ({}, {tokens.COOKIE: "c"}, {"Authorization": "Bearer h"}, "c"),
    ({}, {}, {"Authorization": "Bearer h"}, "h"),
    ({}, {}, {"Authorization": "bearer  h2 "}, "h2"),
    ({}, {}, {"Authorization": "Basic dTpw"}, None),
    ({}, {}, {"Authorization": "Bearer "}, None),
    ({"token": ""}, {}, {}, None),
    ({}, {}, {}, None),
])
def test_where_a_request_carries_it(query, cookies, headers, expected):
    assert tokens.supplied(query, cookies, headers) == expected


def test_matches():
    assert tokens.matches("abc", "abc")
    assert not tokens.matches("abd", "abc")
    assert not tokens.matches("ab", "abc")
    assert not tokens.matches(None, "abc")
    assert not tokens.matches("", "abc")
    assert not tokens.matches("ä", "abc")


def test_page_url():
    assert tokens.page_url("127.0.0.1", 8040, "T") == "http://127.0.0.1:8040/?token=T"
    assert tokens.page_url("::1", 8041, "T") == "http://[::1]:8041/?token=T"
