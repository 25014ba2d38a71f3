"""The fault table: inject faults into short real-time runs of the PCA-ATMD
node set (one process per node, recorder on) and measure what the system did.

Every row is measured, none is assumed:

* **time to detect** (s): from the injection to the first sign, seen from outside, that the
  system noticed -- a ``fallback_passive`` event of the plant, a non-OK ``/diagnostics`` status of
  a node, the launcher seeing a process end, or (launcher faults) every process of the run gone;
* **what the system did**, from the run's own records (events, plant result, exit codes);
* **samples without a command** (``uncontrolled_samples``): samples the plant played without a
  fresh command from the controller, i.e. as the passive TMD (from the plant's ``controlled``
  history over the fault's window, or its ``passive_fallback_samples``); ``None`` where the plant
  left no such history (it was killed, or its launcher was);
* **samples missing from the bag** (``missing_from_bag``): samples the plant played (seen by the
  harness on ``structure/response``) whose stamps the bag does not hold; ``None`` where no bag
  was checked per sample;
* **bag readable**: metadata.yaml present and the bag opened by rosbags' ``AnyReader`` and by the
  ``mcap`` reader; for an unfinished bag, what ``pcatmd analyze`` reads and what opens after
  ``pcatmd bag repair``.

Five runs carry the ten rows: one loop run takes the controller/filter/sensor faults one after
the other (each waits for the system to settle before the next), the others one fault each.
The harness observes the graph with a hidden rclpy node (``/diagnostics``, the events topic, the
floor acceleration, the plant's ``structure/response``) and, for the sensor faults, publishes on
the floor acceleration topic itself, as a faulty sensor driver would.

Real-time runs stamp each sample with the plant node's clock (ROS time), so a
stamp does not name a sample index. The harness names samples by their stamps and turns a stamp
into the plant's sample index k afterwards, from the bag: ``structure/response`` carries exactly
one message per sample (the plant's handshake re-sends of sample 0 go out on the loop topics
only) and the bag holds a run from its sample 0 on (the plant waits for the recorder), so k is
the stamp's rank among the bag's ``structure/response`` stamps.

The package: :mod:`.harness` (rows, observer, bag checks, settings), :mod:`.loop` (a function per
loop fault), :mod:`.kills` (the kill runs), :mod:`.table` (the whole table).
"""

from pcatmd_sim.experiment.faults.harness import (
    INTERLOCK_ROWS,
    MULTI_CONFIG,
    MULTI_VICTIM,
    ROWS,
    FaultRow,
    Observer,
    Settings,
    bag_samples,
    bag_stamps,
    bag_status,
    control_counts,
    graph_run,
    missing_in_windows,
    sample_index,
)
from pcatmd_sim.experiment.faults.kills import atmd_kill_run, launcher_kill_run, node_kill_run
from pcatmd_sim.experiment.faults.loop import LOOP_FAULTS, loop_run
from pcatmd_sim.experiment.faults.table import check_one_atmd_config, format_table, run_fault_table

__all__ = [
    "INTERLOCK_ROWS",
    "LOOP_FAULTS",
    "MULTI_CONFIG",
    "MULTI_VICTIM",
    "ROWS",
    "FaultRow",
    "Observer",
    "Settings",
    "atmd_kill_run",
    "bag_samples",
    "bag_stamps",
    "bag_status",
    "check_one_atmd_config",
    "control_counts",
    "format_table",
    "graph_run",
    "launcher_kill_run",
    "loop_run",
    "missing_in_windows",
    "node_kill_run",
    "run_fault_table",
    "sample_index",
]
