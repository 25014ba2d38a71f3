"""One ATMD's loop nodes in one process, on one executor: ``filter_node`` and
``phase_controller_node`` (and ``velocity_predictor_node`` with ``--with-predictor``, the
servo-velocity actuator's), still separate nodes with their own names, topics, parameters and
``/diagnostics``.

The launch shape between one process per node and everything composed (``pcatmd experiment
--launch per-atmd``): the filter -> controller hop stays in the process (no DDS wake-up of another
process, the costly part of a hop on a small computer, docs/realtime.md), while the plant and
every ATMD's node set are processes of their own (a set can still run on another computer).

Run it as ``ros2 run pcatmd_control atmd_node_set [--with-predictor] --ros-args --params-file
config/paper_specimen.yaml --params-file <run>.yaml -r __ns:=<ns>``; a run params file gives each
node its own section (``/**/filter_node:``, ``/**/phase_controller_node:``), since each node
refuses parameters it does not know.
"""

from __future__ import annotations

import sys

from pcatmd_control.nodes.spin import spin_nodes

#: The option (before ``--ros-args``) that adds the velocity predictor to the set.
WITH_PREDICTOR = "--with-predictor"


def node_names(with_predictor: bool) -> tuple[str, ...]:
    """The nodes of a set, in build order (their node names)."""
    return ("filter_node", "phase_controller_node", *(("velocity_predictor_node",) if with_predictor else ()))


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    ros = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    own = argv[1:ros]
    unknown = [a for a in own if a != WITH_PREDICTOR]
    if unknown:
        print(f"error: atmd_node_set: unknown option {' '.join(unknown)} (allowed: {WITH_PREDICTOR}, then "
              "--ros-args ...)", file=sys.stderr)
        return 2
    from pcatmd_control.nodes.filter_node import FilterNode
    from pcatmd_control.nodes.phase_controller_node import PhaseControllerNode
    from pcatmd_control.nodes.velocity_predictor_node import VelocityPredictorNode

    factories = [FilterNode, PhaseControllerNode]
    if WITH_PREDICTOR in own:
        factories.append(VelocityPredictorNode)
    return spin_nodes(factories, [argv[0], *argv[ros:]])


if __name__ == "__main__":
    sys.exit(main())
