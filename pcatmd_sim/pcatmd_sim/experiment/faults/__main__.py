"""``python -m pcatmd_sim.experiment.faults --child SPEC``: the launcher process of the launcher
rows (:func:`pcatmd_sim.experiment.faults.kills._child`)."""

import sys

from pcatmd_sim.experiment.faults.kills import CHILD, _child

if len(sys.argv) == 3 and sys.argv[1] == CHILD:
    sys.exit(_child(sys.argv[2]))
