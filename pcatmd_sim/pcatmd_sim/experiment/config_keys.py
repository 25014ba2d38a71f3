"""The config file's ``/**`` entry goes to every node of a run as ``--params-file``, and a node
refuses at start any parameter it does not declare (docs/nodes.md). So a key there that some
node of the run lacks -- a typo such as ``stale_timout_s``, or a filter-only key -- would let
``pcatmd experiment`` start the graph and fail in that node. :func:`check_config_for_nodes`
refuses it first, in one line, as every other option is checked before a node starts."""

from __future__ import annotations

import importlib
from collections.abc import Iterable
from pathlib import Path

from pcatmd_control.config.key_hints import did_you_mean
from pcatmd_control.errors import ConfigError

#: Parameters rclpy declares on every node itself (not in the nodes' PARAMS).
RCLPY_DECLARED = ("use_sim_time", "start_type_description_service")

_MODULES = {"plant_node": "pcatmd_sim.nodes.plant_node",
            "bag_recorder_node": "pcatmd_sim.nodes.bag_recorder_node",
            "filter_node": "pcatmd_control.nodes.filter_node",
            "phase_controller_node": "pcatmd_control.nodes.phase_controller_node",
            "velocity_predictor_node": "pcatmd_control.nodes.velocity_predictor_node"}


def node_parameter_names(executable: str) -> set[str]:
    """Names a node declares besides ``specimen.*`` / ``gains.*`` (its PARAMS, executor, rclpy's)."""
    from pcatmd_control.nodes import parameters as prm

    module = importlib.import_module(_MODULES[executable])
    node_class = next(v for v in vars(module).values()
                      if isinstance(v, type) and hasattr(v, "PARAMS") and v.__module__ == module.__name__)
    return {s.name for s in (prm.EXECUTOR, *node_class.PARAMS)} | set(RCLPY_DECLARED)


def check_config_for_nodes(config: str | Path, executables: Iterable[str]) -> None:
    """Raise :class:`ConfigError` naming the first key of ``config``'s parameters outside
    ``specimen.*`` and ``gains.*`` that one of ``executables`` does not declare."""
    from pcatmd_control.config.specimen import read_parameter_file

    keys = [k for k in read_parameter_file(config) if not k.startswith(("specimen.", "gains."))]
    if not keys:
        return
    declared = {exe: node_parameter_names(exe) for exe in dict.fromkeys(executables)}
    for key in keys:
        lacking = [exe for exe, names in declared.items() if key not in names]
        if lacking:
            have = [exe for exe in declared if exe not in lacking]
            if have:  # a real parameter, only not of every node
                hint = f" (only {', '.join(have)} declare{'s' if len(have) == 1 else ''} it)"
            else:
                known = sorted(set().union(*declared.values()))
                hint = did_you_mean(key, known, quote="'")
            raise ConfigError(f"{config}: {key}: not a parameter of {', '.join(lacking)}{hint}; the file "
                              "goes to every node of the run as --params-file, and a node refuses a "
                              "parameter it does not declare")
