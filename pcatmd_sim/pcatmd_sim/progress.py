"""A dependency-free progress bar for long jobs (campaigns, `--record all`), on stderr."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``with Progress(total, "simulate") as p: ... p.advance(label)``; silent when not a TTY
    unless ``always`` (then one line per step, which reads well in CI logs)."""

    def __init__(self, total: int, title: str, stream: TextIO | None = None, always: bool = True) -> None:
        self.total = max(int(total), 1)
        self.title = title
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self.start = time.monotonic()
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.always = always

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()

    def advance(self, label: str = "") -> None:
        self.done += 1
        elapsed = time.monotonic() - self.start
        width = 24
        filled = int(width * self.done / self.total)
        bar = "#" * filled + "-" * (width - filled)
        eta = elapsed / self.done * (self.total - self.done)
        line = f"{self.title} [{bar}] {self.done}/{self.total} {label} ({elapsed:.1f} s, eta {eta:.0f} s)"
        if self.tty:
            self.stream.write("\r" + line.ljust(100))
            self.stream.flush()
        elif self.always:
            self.stream.write(line + "\n")
            self.stream.flush()
