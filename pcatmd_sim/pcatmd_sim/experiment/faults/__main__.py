"""``python -m pcatmd_sim.experiment.faults --child SPEC``: the launcher process of the launcher
rows (:func:`pcatmd_sim.experiment.faults.kills.child_main`)."""

import sys

from pcatmd_sim.experiment.faults.kills import CHILD, child_main

if len(sys.argv) == 3 and sys.argv[1] == CHILD:
    sys.exit(child_main(sys.argv[2]))
