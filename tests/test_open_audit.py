"""The canary audit itself: it must notice an open of a watched file (else every test that
relies on it could not fail)."""

import pytest

from tests.open_audit import never_opened


def test_an_open_of_a_watched_file_fails_and_others_pass(tmp_path):
    watched, other = tmp_path / "canary.txt", tmp_path / "fine.txt"
    watched.write_text("canary")
    other.write_text("ok")
    with pytest.raises(AssertionError, match="canary.txt"):
        with never_opened([watched]):
            watched.read_text()
    with never_opened([watched]):
        other.read_text()
