"""The one check every bad-input test of the command line makes."""

from __future__ import annotations


def assert_one_error_line(code: int, out: str, err: str, *needles: str) -> None:
    """Exit status 2, nothing on stdout, one ``uavqirl: error:`` line on stderr (no traceback)
    holding every needle."""
    assert code == 2, err
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("uavqirl: error: ")
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
