"""Progress bars in a log file are lines a reader can tail, not megabytes of redraws."""

from __future__ import annotations

import io

from camp import progress
from camp.progress import progress_bar


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _run(stream: io.StringIO, steps: int, **kwargs) -> str:
    bar = progress_bar(range(steps), desc="train head (dp)", file=stream, leave=False, **kwargs)
    for i in bar:
        if i % 100 == 0:
            bar.set_postfix(dp=1.0 / (i + 1))
    return stream.getvalue()


def test_in_a_log_file_a_bar_writes_few_whole_lines_and_its_last_state():
    text = _run(io.StringIO(), 5000)  # thousands of updates within one LOG_INTERVAL_S
    assert "\r" not in text
    lines = text.splitlines()
    assert 2 <= len(lines) <= 4, lines  # its start, its end (and the end's final rate)
    assert lines[0].startswith("train head (dp):   0%")
    assert "5000/5000" in lines[-1] and "dp=" in lines[-1]


def test_in_a_log_file_a_line_is_written_every_interval(monkeypatch):
    monkeypatch.setattr(progress, "LOG_INTERVAL_S", 0.0)
    lines = _run(io.StringIO(), 50, mininterval=0.0, miniters=1).splitlines()
    assert len(lines) >= 50 and all("train head (dp)" in line for line in lines)


def test_in_a_terminal_the_bar_redraws_in_place():
    text = _run(_Terminal(), 500)
    assert "\r" in text and "\n" not in text.rstrip("\n")
