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
loop fault), :mod:`.kills` (the kill runs), :mod:`.table` (the whole table). Here: the table and
its rows; the parts a harness of its own builds on (observer, settings, bag checks) are imported
from :mod:`.harness`, where they are defined.
"""

from pcatmd_sim.experiment.faults.harness import INTERLOCK_ROWS, MULTI_CONFIG, MULTI_VICTIM, ROWS, FaultRow
from pcatmd_sim.experiment.faults.table import check_one_atmd_config, format_table, run_fault_table

__all__ = [
    "INTERLOCK_ROWS",
    "MULTI_CONFIG",
    "MULTI_VICTIM",
    "ROWS",
    "FaultRow",
    "check_one_atmd_config",
    "format_table",
    "run_fault_table",
]
