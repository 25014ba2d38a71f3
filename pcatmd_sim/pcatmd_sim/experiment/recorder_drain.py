"""How long a run waits for its recorder after the plant's last sample: as long as the recorder
makes progress (docs/lifecycle.md "The recorder takes every sample").

The recorder (``exit_on_run_end``) closes its bag by itself once it holds every sample the plant
played, and gives up by itself when none has come for its ``GIVE_UP_S`` (5 s). What it cannot
decide is being frozen: a SIGSTOPped or unscheduled recorder, or one that never saw the run's
end. So the launcher keeps the run's writers (which resend what the recorder has not
acknowledged) while the recorder keeps writing, and stops it once it has written nothing for
:data:`RECORDER_IDLE_S`. A fixed budget would cut a loaded recorder that is still draining a
long backlog, and hold a frozen one for no gain.

Progress is what the recorder itself writes, once a second, to its ``progress_file``: the count
of run messages it has written to the bag (``/diagnostics`` beats aside: they never stop, and
they are not the run's data). Pure Python, no rclpy: the recorder node writes, the launcher reads.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

#: Longest time (s) the recorder may write nothing before the run stops it. Longer than the
#: nodes' 10 s DDS participant lease (fastdds_discovery.xml): a recorder silent for longer has been
#: dropped by the writers, which then never resend what it lacks, so waiting on gains nothing;
#: and longer than the recorder's own 5 s give-up, so a recorder that is running decides itself.
RECORDER_IDLE_S = 15.0
#: The recorder's progress file in the run's directory (the launcher passes its path).
PROGRESS_FILE = "bag_recorder_node.progress"


def write_progress(path: str | Path, written: int) -> None:
    """Store ``written`` (messages written to the bag) in ``path``, whole or not at all."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(f"{int(written)}\n")
    os.replace(tmp, path)


def read_progress(path: str | Path) -> int | None:
    """The count in ``path``; None before the recorder's first one (or an unreadable file)."""
    try:
        return int(Path(path).read_text().strip())
    except (OSError, ValueError):
        return None


class DrainProgress:
    """Whether a recorder is still making progress: its progress count changed within the last
    ``idle_s`` (s). The idle time counts from the first look (the end of the run), so a recorder
    that never writes is stopped ``idle_s`` after it."""

    def __init__(self, path: str | Path, idle_s: float = RECORDER_IDLE_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        self.idle_s = float(idle_s)
        self._clock = clock
        self._count: int | None = None
        self._since: float | None = None

    def progressing(self) -> bool:
        """Look at the recorder's count: False once it has not changed for ``idle_s``."""
        now = self._clock()
        count = read_progress(self.path)
        if self._since is None or count != self._count:
            self._count, self._since = count, now
        return now - self._since < self.idle_s

    @property
    def written(self) -> int | None:
        """The recorder's count at the last look (None: none yet)."""
        return self._count


def wait_while_progressing(wait_exit: Callable[[float], int | None], progress: DrainProgress,
                           poll_s: float = 0.1) -> int | None:
    """The recorder's exit code, waiting as long as ``progress`` says it makes progress; None
    when it stopped making progress first. ``wait_exit(t)``: its exit code within ``t`` (s), or
    None (and it may raise, e.g. on Ctrl-C)."""
    while True:
        code = wait_exit(poll_s)
        if code is not None:
            return code
        if not progress.progressing():
            return None
