"""A progress line for long commands: elapsed time and the pipeline's current stage, on stderr.

The pipeline logs its stages (``pipeline: planning with astar on maze1``, ``generating``,
``flying``) at INFO; :func:`busy` shows them, with the time elapsed, on a tqdm line that
appears only after ``delay_s`` and only on a terminal, so short commands, pipes and ``--json``
output stay as they are.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import threading
from collections.abc import Iterator

__all__ = ["busy"]


class _StageHandler(logging.Handler):
    """Keeps the last stage message the pipeline logged."""

    def __init__(self) -> None:
        super().__init__(level=logging.INFO)
        self.stage = ""

    def emit(self, record: logging.LogRecord) -> None:
        self.stage = record.getMessage().removeprefix("pipeline: ")


@contextlib.contextmanager
def busy(label: str, delay_s: float = 1.0, period_s: float = 0.5) -> Iterator[None]:
    """Show ``label``, the elapsed time and the pipeline's stage on stderr while the block runs
    (after ``delay_s``, refreshed every ``period_s``; nothing when stderr is not a terminal)."""
    if sys.stderr is None or not sys.stderr.isatty():  # None: closed when the command started
        yield
        return
    from tqdm import tqdm

    log = logging.getLogger("quadopt.pipeline")
    handler = _StageHandler()
    log.addHandler(handler)
    old_level = log.level
    log.setLevel(min(old_level or logging.WARNING, logging.INFO))
    done = threading.Event()

    def show() -> None:
        if done.wait(delay_s):
            return
        with tqdm(total=None, desc=label, bar_format="{desc} {elapsed} {postfix}", file=sys.stderr,
                  leave=False) as bar:
            while not done.wait(period_s):
                bar.set_postfix_str(handler.stage, refresh=False)
                bar.update(0)
                bar.refresh()

    thread = threading.Thread(target=show, name="quadopt-progress", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join(timeout=1.0)
        log.removeHandler(handler)
        log.setLevel(old_level)
