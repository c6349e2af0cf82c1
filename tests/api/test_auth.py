"""Bearer token: where it comes from, how the token file is made, how requests are checked."""

from __future__ import annotations

import stat

import pytest

from rig.api.auth import TOKEN_ENV, TokenFileError, is_loopback, load_or_create_token


def test_token_file_is_created_owner_only_and_reused(data_dir):
    first = load_or_create_token(data_dir, environ={})
    assert first.path == data_dir / "api-token"
    assert stat.S_IMODE(first.path.stat().st_mode) == 0o600
    assert len(first.secret) >= 32
    again = load_or_create_token(data_dir, environ={})
    assert again.secret == first.secret


def test_environment_token_wins_and_makes_no_file(data_dir):
    token = load_or_create_token(data_dir, environ={TOKEN_ENV: "  from-env  "})
    assert token.secret == "from-env" and token.path is None
    assert not (data_dir / "api-token").exists()


def test_token_file_readable_by_others_is_refused(data_dir):
    path = load_or_create_token(data_dir, environ={}).path
    path.chmod(0o644)
    with pytest.raises(TokenFileError, match="owner only"):
        load_or_create_token(data_dir, environ={})


def test_empty_token_file_is_refused(data_dir):
    path = load_or_create_token(data_dir, environ={}).path
    path.write_text("\n")
    with pytest.raises(TokenFileError, match="empty"):
        load_or_create_token(data_dir, environ={})


@pytest.mark.parametrize(
    "host, expected",
    [("127.0.0.1", True), ("127.8.9.1", True), ("::1", True), ("localhost", True), ("10.0.0.5", False), (None, False), ("example.org", False)],
)
def test_loopback_detection(host, expected):
    assert is_loopback(host) is expected


def test_token_matches_in_constant_time_comparison(data_dir):
    token = load_or_create_token(data_dir, environ={TOKEN_ENV: "abc"})
    assert token.matches("abc") and not token.matches("abd") and not token.matches("")
