"""Progress bars that read well both in a terminal and in a log file.

In a terminal (or a notebook) this is tqdm as usual. When stderr is a file or a pipe, as under
``nohup camp-cli bench ... > bench.log``, a plain tqdm bar redraws itself with carriage returns
several times a second: an hour's training leaves megabytes of one "line" that ``tail`` and
``grep`` cannot read. There the bar instead writes one ordinary line every ``LOG_INTERVAL_S``
seconds (and its last state), so a log shows where a long run is and how fast it goes.
"""

from __future__ import annotations

import sys
from typing import Any, TextIO

from tqdm.auto import tqdm as tqdm_auto

#: Seconds between two lines of a bar that writes to a log file.
LOG_INTERVAL_S = 30.0


class _LineWriter:
    """A stream for tqdm that turns each redraw into one line of its own (blank redraws,
    which only clear the line, are dropped)."""

    def __init__(self, stream: TextIO):
        self.stream = stream

    def write(self, text: str) -> None:
        text = text.replace("\r", "").rstrip()
        if text:
            self.stream.write(text + "\n")

    def flush(self) -> None:
        self.stream.flush()


class _LogBar(tqdm_auto):
    """A bar in line mode: a new postfix or description waits for the next line instead of
    forcing one (the trainings set their loss every few steps)."""

    def set_postfix(self, ordered_dict: Any = None, refresh: bool = True, **kwargs: Any) -> None:
        super().set_postfix(ordered_dict, refresh=False, **kwargs)

    def set_description(self, desc: str | None = None, refresh: bool = True) -> None:
        super().set_description(desc, refresh=False)


def _writes_to_a_log(stream: TextIO) -> bool:
    """Whether a bar on ``stream`` would land in a file or a pipe: no terminal, no notebook."""
    in_notebook = any(c.__module__ == "tqdm.notebook" for c in tqdm_auto.__mro__)
    isatty = getattr(stream, "isatty", None)
    return not in_notebook and not (callable(isatty) and isatty())


def progress_bar(iterable: Any = None, **kwargs: Any) -> Any:
    """``tqdm(iterable, **kwargs)``, in line mode when stderr is not a terminal (see above)."""
    stream = kwargs.get("file") or sys.stderr
    if _writes_to_a_log(stream):
        kwargs.update(file=_LineWriter(stream), mininterval=max(kwargs.get("mininterval", 0.0),
                                                                LOG_INTERVAL_S),
                      ascii=True, dynamic_ncols=False, ncols=kwargs.get("ncols", 100),
                      leave=True)  # the last state is a line too
        kwargs.setdefault("maxinterval", LOG_INTERVAL_S * 2)
        return _LogBar(iterable, **kwargs)
    return tqdm_auto(iterable, **kwargs)
