"""The run waits for its recorder as long as the recorder keeps writing, and stops it once it
has written nothing for RECORDER_IDLE_S (pcatmd_sim.experiment.recorder_drain; docs/lifecycle.md
"The recorder takes every sample"). A stepped clock: the rule is on counts, not on this
machine's speed."""

from __future__ import annotations

from pcatmd_sim.experiment.recorder_drain import (
    RECORDER_IDLE_S,
    DrainProgress,
    read_progress,
    wait_while_progressing,
    write_progress,
)


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class _Recorder:
    """A recorder seen through its progress file: each wait of the launcher advances the clock
    by what it asked for; the recorder writes ``per_wait`` more messages a wait for ``writing``
    waits, then nothing; it exits after ``exits_after`` waits (None: never)."""

    def __init__(self, path, clock: _Clock, writing: int, per_wait: int = 10, exits_after: int | None = None):
        self.path, self.clock, self.writing, self.per_wait = path, clock, writing, per_wait
        self.exits_after, self.waits, self.count = exits_after, 0, 0

    def wait_exit(self, t: float) -> int | None:
        self.waits += 1
        self.clock.t += t
        if self.waits <= self.writing:
            self.count += self.per_wait
            write_progress(self.path, self.count)
        if self.exits_after is not None and self.waits >= self.exits_after:
            return 0
        return None


def test_the_progress_file_holds_the_last_count_and_none_before_the_first(tmp_path):
    path = tmp_path / "rec.progress"
    assert read_progress(path) is None
    write_progress(path, 12)
    write_progress(path, 3000)
    assert read_progress(path) == 3000
    assert [p.name for p in tmp_path.iterdir()] == ["rec.progress"]  # no temporary file left


def test_a_recorder_that_keeps_writing_is_waited_for_however_long_it_takes(tmp_path):
    """Writing for 10 x the idle budget (a long backlog on a loaded machine): waited for until it
    exits by itself, never cut."""
    clock = _Clock()
    path = tmp_path / "rec.progress"
    waits = int(10 * RECORDER_IDLE_S / 0.1)
    rec = _Recorder(path, clock, writing=waits, exits_after=waits)
    t0 = clock.t
    code = wait_while_progressing(rec.wait_exit, DrainProgress(path, clock=clock), poll_s=0.1)
    assert code == 0 and rec.waits == waits
    assert clock.t - t0 > 9 * RECORDER_IDLE_S


def test_a_recorder_that_stops_writing_is_given_up_on_after_the_idle_budget(tmp_path):
    """Writes for 30 waits (3 s), then is frozen: given up on once RECORDER_IDLE_S have passed
    without a new count, not before."""
    clock = _Clock()
    path = tmp_path / "rec.progress"
    rec = _Recorder(path, clock, writing=30)
    progress = DrainProgress(path, clock=clock)
    assert wait_while_progressing(rec.wait_exit, progress, poll_s=0.1) is None
    assert progress.written == 300
    idle_waits = rec.waits - 30
    assert round(RECORDER_IDLE_S / 0.1) <= idle_waits <= round(RECORDER_IDLE_S / 0.1) + 1


def test_a_recorder_that_never_writes_is_given_up_on_the_idle_budget_after_the_run(tmp_path):
    clock = _Clock()
    rec = _Recorder(tmp_path / "none.progress", clock, writing=0)
    t0 = clock.t
    assert wait_while_progressing(rec.wait_exit, DrainProgress(rec.path, clock=clock), poll_s=0.1) is None
    assert RECORDER_IDLE_S <= clock.t - t0 <= RECORDER_IDLE_S + 0.2


def test_a_recorder_that_exits_is_answered_with_its_code_at_once(tmp_path):
    clock = _Clock()
    rec = _Recorder(tmp_path / "rec.progress", clock, writing=0, exits_after=1)
    assert wait_while_progressing(rec.wait_exit, DrainProgress(rec.path, clock=clock)) == 0
    assert rec.waits == 1


def test_the_idle_budget_outlasts_the_lease_and_the_recorders_own_give_up():
    """Longer than the nodes' 10 s participant lease (a recorder silent for longer has lost its
    writers) and than the recorder's own 5 s give-up (a running recorder decides itself)."""
    import re

    from helpers.paths import REPO
    from pcatmd_sim.nodes.bag_recorder_node import GIVE_UP_S

    profile = REPO / "pcatmd_control" / "pcatmd_control" / "nodes" / "fastdds_discovery.xml"
    lease = re.search(r"<leaseDuration><sec>(\d+)</sec></leaseDuration>", profile.read_text())
    assert lease is not None
    assert int(lease.group(1)) < RECORDER_IDLE_S and RECORDER_IDLE_S > GIVE_UP_S
