"""Every pcatmd node parameter, declared with a descriptor a user can read (`ros2 param describe`).

A parameter is a :class:`ParamSpec`: name, default, type, a description that carries the unit,
an inclusive range where one exists (a ``FloatingPointRange`` / ``IntegerRange`` in the
descriptor), the allowed values of a string, and whether it is read-only. :func:`declare` turns
the specs into declared parameters on a node, taking each value from the node's overrides
(``--params-file``, ``-p``) when one is given and checking it here first, so a wrong value is one
line naming the key (:class:`ParameterError`), never an rclpy traceback. Integers given for a
``double`` are taken as doubles (``-p pga_gal:=65``), a single string for a ``string[]`` as a
one-element list.

:func:`unknown_overrides` lists overrides that no declaration took: a misspelled key in a params
file is refused at start with its name (nodes are not created with
``automatically_declare_parameters_from_overrides``).

The specimen tree (``specimen.*``, see ``config/paper_specimen.yaml`` and
:func:`pcatmd_control.config.specimen.specimen_from_parameters`) and the gains are declared on every
node, so one ``/**`` params file serves the whole node set; the specimen is read-only (the model
is fixed for a run: restart the node to change it).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from pcatmd_control.config.key_hints import did_you_mean
from pcatmd_control.errors import ConfigError

KINDS = ("bool", "int", "double", "str", "int[]", "double[]", "str[]")


class ParameterError(ConfigError):
    """A parameter override that is unknown, of the wrong type or out of range (names the key)."""


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter. ``description`` says what it is and its unit; ``low``/``high`` are an
    inclusive range (numbers only); ``choices`` the allowed strings; ``read_only`` (the default)
    for everything read once at start."""

    name: str
    default: Any
    kind: str
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    #: Read once at start; only parameters a node re-reads while running (the gains) are settable.
    read_only: bool = True
    #: A number that must be > 0 (a range cannot say "0 excluded": the descriptor says it in
    #: additional_constraints and carries no range).
    positive: bool = False

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"{self.name}: kind must be one of {KINDS}, got {self.kind!r}")

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.choices:
            d.additional_constraints = "one of: " + ", ".join(self.choices)
        if self.positive:
            d.additional_constraints = "> 0" + ("" if self.high is None else f", <= {self.high:g}")
            return d
        if self.low is not None or self.high is not None:
            lo = -math.inf if self.low is None else self.low
            hi = math.inf if self.high is None else self.high
            if self.kind == "double":
                d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi))]
            elif self.kind == "int":
                big = 2**63 - 1
                d.integer_range = [IntegerRange(from_value=int(max(lo, -big)), to_value=int(min(hi, big)))]
        return d

    def check(self, value: Any) -> Any:
        """``value`` coerced to this parameter's type, or :class:`ParameterError` naming the key."""
        v = _coerce(self, value)
        if self.kind in ("int", "double"):
            if math.isnan(v):
                raise ParameterError(f"{self.name}: must be a number, got nan")
            if self.positive and not v > 0:
                raise ParameterError(f"{self.name}: must be > 0, got {v:g} ({self.description})")
            if (self.low is not None and v < self.low) or (self.high is not None and v > self.high):
                lo = "-inf" if self.low is None else f"{self.low:g}"
                hi = "inf" if self.high is None else f"{self.high:g}"
                raise ParameterError(f"{self.name}: {v:g} is outside [{lo}, {hi}] "
                                     f"({self.description})")
        if self.choices and v not in self.choices:
            raise ParameterError(f"{self.name}: expected one of {', '.join(self.choices)}, got {v!r}")
        return v


#: The Python type of each parameter kind (the type of a field of :func:`spec_dataclass`).
#: Arrays are tuples: the dataclass is frozen.
PY_TYPES: dict[str, Any] = {"bool": bool, "int": int, "double": float, "str": str, "int[]": tuple[int, ...],
                            "double[]": tuple[float, ...], "str[]": tuple[str, ...]}
_CAST = {"bool": bool, "int": int, "double": float, "str": str, "int[]": tuple, "double[]": tuple,
         "str[]": tuple}


def spec_dataclass(name: str, specs: Iterable[ParamSpec], doc: str) -> type:
    """A frozen dataclass ``name`` with one field per spec (its name, the Python type of its kind,
    its default) and ``from_node(node)`` building it from a node's declared values: a node's
    parameters read once, by name and type, from the one list that declares them. The class
    docstring is ``doc`` followed by every field's description (with its unit)."""
    specs = tuple(specs)
    fields = [(s.name, PY_TYPES[s.kind], dataclasses.field(default=(
        tuple(s.default) if isinstance(s.default, list) else s.default))) for s in specs]
    cls = dataclasses.make_dataclass(name, fields, frozen=True)
    cls.__doc__ = doc + "\n\nAttributes:\n" + "\n".join(f"    {s.name}: {s.description}" for s in specs)

    def from_node(klass: type, node: Any) -> Any:
        return klass(**{s.name: _CAST[s.kind](node.p(s.name)) for s in specs})

    cls.from_node = classmethod(from_node)  # type: ignore[attr-defined]
    return cls


def _coerce(spec: ParamSpec, value: Any) -> Any:
    kind, name = spec.kind, spec.name
    want = {"bool": "true or false", "int": "an integer", "double": "a number", "str": "a string",
            "int[]": "a list of integers", "double[]": "a list of numbers",
            "str[]": "a list of strings"}[kind]
    bad = ParameterError(f"{name}: expected {want}, got {value!r}")
    if kind == "bool":
        if isinstance(value, bool):
            return value
        raise bad
    if kind == "int":
        if isinstance(value, bool):
            raise bad
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise bad
    if kind == "double":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad
        return float(value)
    if kind == "str":
        if isinstance(value, str):
            return value
        raise bad
    if kind == "str[]" and isinstance(value, str):
        return [value]  # `-p topics:=/a` gives a string: a one-element list
    if isinstance(value, str | bytes) or not isinstance(value, Iterable):
        raise bad
    items = list(value)
    if kind == "str[]":
        if all(isinstance(v, str) for v in items):
            return items
        raise bad
    if any(isinstance(v, bool) for v in items):
        raise bad
    if kind == "int[]":
        if all(isinstance(v, int) or (isinstance(v, float) and v.is_integer()) for v in items):
            return [int(v) for v in items]
        raise bad
    if all(isinstance(v, int | float) for v in items):
        return [float(v) for v in items]
    raise bad


def declare(node: Any, specs: Iterable[ParamSpec], overrides: Mapping[str, Any]) -> None:
    """Declare ``specs`` on ``node`` with the override value where given (checked first)."""
    from rclpy.parameter import Parameter

    for spec in specs:
        if node.has_parameter(spec.name):
            continue
        value = spec.check(overrides.get(spec.name, spec.default))
        if isinstance(value, list) and not value:
            typ = {"str[]": Parameter.Type.STRING_ARRAY, "double[]": Parameter.Type.DOUBLE_ARRAY,
                   "int[]": Parameter.Type.INTEGER_ARRAY}[spec.kind]
            node.declare_parameter(spec.name, typ, spec.descriptor(), ignore_override=True)
        else:
            node.declare_parameter(spec.name, value, spec.descriptor(), ignore_override=True)


def value_of(node: Any, name: str) -> Any:
    """A declared parameter's value as plain Python (arrays as lists; an empty array as [])."""
    from rclpy.exceptions import ParameterUninitializedException

    try:
        v = node.get_parameter(name).value
    except ParameterUninitializedException:
        return []
    if v is None:
        return []
    if not isinstance(v, str | bytes | bool | int | float):
        return list(v)
    return v


def unknown_overrides(node: Any, overrides: Iterable[str]) -> list[str]:
    """Override names the node declared no parameter for."""
    return sorted(n for n in overrides if not node.has_parameter(n))


def unknown_message(node_name: str, names: list[str], known: Iterable[str]) -> str:
    """One line: the unknown keys, each with the closest known name when there is one."""
    known = sorted(set(known))
    parts = [f"'{n}'" + did_you_mean(n, known, quote="'") for n in names]
    return (f"{node_name}: unknown parameter{'s' if len(names) > 1 else ''} {', '.join(parts)} "
            f"from --params-file/-p; `ros2 param list` on the node shows the known ones")


# --- shared parameters -------------------------------------------------------------------------

EXECUTORS = ("events", "single")
CLOCKS = ("lockstep", "realtime")

EXECUTOR = ParamSpec("executor", "events", "str",
                     "executor the node process spins on: events = rclpy's C++ EventsExecutor (the "
                     "default, faster per message), single = SingleThreadedExecutor", choices=EXECUTORS)
CLOCK = ParamSpec("clock", "lockstep", "str",
                  "the loop's clock mode. lockstep: sim time on /clock, reliable lossless topics "
                  "(keep 1000); realtime: wall clock, loop subscriptions keep the newest 2 samples and "
                  "a sample older than one period (specimen.sample_time_s) is dropped and counted",
                  choices=CLOCKS, read_only=True)
EXIT_ON_RUN_END = ParamSpec("exit_on_run_end", False, "bool",
                            "exit cleanly (code 0) when the plant announces the end of a run "
                            "(run_finished / run_aborted on experiment/events)")
MIN_SUBSCRIBERS = ParamSpec("min_subscribers", 0, "int",
                            "answer the first sample only once the output topic is matched with this "
                            "many readers (the next node + a recorder); 0 = do not wait", low=0, high=100)
STALE_TIMEOUT = ParamSpec("stale_timeout_s", 0.25, "double",
                          "input liveness (s): with no input for this long the node reports STALE on "
                          "/diagnostics; an input pair still incomplete after it is reported too",
                          low=0.01, high=60.0)

SENSOR_QOS = ParamSpec("sensor_qos", "auto", "str",
                       "reliability of the loop's readers. auto = reliable, turning best effort when a "
                       "best-effort writer (an IMU driver on qos_profile_sensor_data) appears: matches "
                       "every writer; reliable: reliable writers only; best_effort: every writer from "
                       "the start; best_available (Jazzy: chosen once at start from the writers "
                       "already there)",
                       choices=("auto", "reliable", "best_effort", "best_available"))
LATE_TOLERANCE = ParamSpec("late_tolerance_s", 0.0, "double",
                           "real time: a sample stamped more than this (s) before the node clock is "
                           "dropped and counted (stale_samples_dropped); 0 = one sample time "
                           "(specimen.sample_time_s). A sensor whose driver stamps late needs more",
                           low=0.0, high=60.0)

#: The specimen tree: ``name -> (kind, description with unit, low, high)``. Mirrors what
#: :func:`pcatmd_control.config.specimen.specimen_from_parameters` reads (tests/test_node_parameters.py
#: checks the two agree).
SPECIMEN: dict[str, tuple[str, str, float | None, float | None]] = {
    "specimen.name": ("str", "name of the test set-up (free text)", None, None),
    "specimen.sample_time_s": ("double", "sample time Δt of the whole loop (s); the paper: 0.005 s",
                               1e-6, 10.0),
    "specimen.building.floor_masses_kg": ("double[]", "floor masses, 1st floor first (kg), Table 1",
                                          None, None),
    "specimen.building.storey_stiffness_n_per_m": ("double[]", "storey stiffnesses, 1st storey first (N/m), "
                                                   "Table 1", None, None),
    "specimen.building.damping_kind": ("str", "structural damping: modal | rayleigh", None, None),
    "specimen.building.damping_ratios": ("double[]", "damping ratios (1): one for all modes or one per "
                                         "mode (modal), two (rayleigh)", None, None),
    "specimen.building.damping_modes": ("int[]", "the two modes (1-based) Rayleigh damping is matched at",
                                        None, None),
    "specimen.atmd.floor": ("int", "floor (1..N) that carries the ATMD", 1, 10000),
    "specimen.atmd.slider_mass_kg": ("double", "slider mass md (kg), Table 2", 0.0, None),
    "specimen.atmd.inertial_mass_kg": ("double", "inertial mass mi of the rotating parts (kg), Table 2",
                                       0.0, None),
    "specimen.atmd.stiffness_n_per_m": ("double", "virtual spring kd (N/m), Table 2", 0.0, None),
    "specimen.atmd.damping_n_s_per_m": ("double", "virtual damper cd (N·s/m), Table 2", 0.0, None),
    "specimen.filter.sos": ("double[]", "accelerometer band-pass filter (Eqs. 6-7) as second-order "
                            "sections [b0 b1 b2 1 a1 a2] x n, flattened (1)", None, None),
    "specimen.filter.numerator": ("double[]", "filter numerator b0..bn (1), if no sos is given",
                                  None, None),
    "specimen.filter.denominator": ("double[]", "filter denominator 1, a1..an (1), if no sos is given",
                                    None, None),
    "specimen.design.control_weight_R": ("double", "gain design: weight R on u² (1/N²), Sec. 4.5",
                                         0.0, None),
    "specimen.design.structure_weight": ("double", "gain design: Q = w·ks on displacements, w·ms on "
                                         "velocities (1), Sec. 4.5", 0.0, None),
    "specimen.design.max_spectral_radius": ("double", "gain design: largest closed-loop spectral radius "
                                            "allowed (1)", 0.0, 1.0),
    "specimen.design.min_damping_ratio": ("double", "gain design: smallest closed-loop damping ratio "
                                          "allowed (1)", 0.0, 1.0),
    "specimen.atmd.limits.stroke_m": ("double", "largest slider stroke the hardware can travel (m); a "
                                      "run beyond it is flagged", 0.0, None),
    "specimen.atmd.limits.motor_force_n": ("double", "largest motor force (N): active + virtual spring "
                                           "+ damper; a run beyond it is flagged", 0.0, None),
    "specimen.atmd.limits.velocity_m_s": ("double", "largest slider speed relative to its floor (m/s); "
                                          "a run beyond it is flagged", 0.0, None),
    "specimen.atmd.limits.power_w": ("double", "largest motor power |force · relative velocity| (W); a "
                                     "run beyond it is flagged", 0.0, None),
    # Filter design (docs/filter_design.md): used only when no filter.sos / numerator is given.
    "specimen.filter.design.target_mode": ("int", "filter design: mode (1-based) the filter passes "
                                           "with about 0° phase", 1, 10000),
    "specimen.filter.design.phase_target_deg": ("double", "filter design: phase at the target mode (deg)",
                                                None, None),
    "specimen.filter.design.next_phase_target_deg": ("double", "filter design: phase at the next mode "
                                                     "(deg)", None, None),
    "specimen.filter.design.phase_tolerance_deg": ("double", "filter design: allowed phase error (deg)",
                                                   0.0, None),
    "specimen.filter.design.max_higher_mode_gain": ("double", "filter design: largest gain above the "
                                                    "next mode (1)", 0.0, None),
    # Robust gain design (docs/design.md): margins and the model-error set.
    "specimen.design.robustness.Ga_scale": ("double", "robust design: stable for Ga scaled over [0, k] (1)",
                                            0.0, None),
    "specimen.design.robustness.ga_scale": ("double", "robust design: stable for ga scaled over [0, k] (1)",
                                            0.0, None),
    "specimen.design.robustness.storey_stiffness_pct": ("double", "error set: each storey stiffness ± (%)",
                                                        0.0, 100.0),
    "specimen.design.robustness.floor_mass_pct": ("double", "error set: each floor mass ± (%)", 0.0, 100.0),
    "specimen.design.robustness.atmd_stiffness_pct": ("double", "error set: ATMD kd ± (%)", 0.0, 100.0),
    "specimen.design.robustness.atmd_damping_pct": ("double", "error set: ATMD cd ± (%)", 0.0, 100.0),
    "specimen.design.robustness.atmd_mass_pct": ("double", "error set: ATMD md and mi ± (%)", 0.0, 100.0),
    "specimen.design.robustness.max_corners": ("int", "error set: corners checked", 0, None),
    "specimen.design.robustness.random_samples": ("int", "error set: random models checked", 0, None),
    "specimen.design.robustness.seed": ("int", "error set: seed of the random models", 0, None),
    "specimen.design.robustness.command_delay_samples": ("int", "robust design: stable with the command held "
                                                         "0..D extra samples (samples)", 0, 10),
    # Stroke / force limits of the gain design (docs/design.md): read by the design only.
    "specimen.design.response_limits.stroke_peak_m": ("double", "gain design: peak stroke of every ATMD (m)",
                                                      0.0, None),
    "specimen.design.response_limits.force_peak_n": ("double", "gain design: peak force of every ATMD (N)",
                                                     0.0, None),
    "specimen.design.response_limits.motor_force_peak_n": ("double", "gain design: peak of the motor's whole "
                                                           "force u + kd·stroke + cd·v_rel of every ATMD (N)",
                                                           0.0, None),
    "specimen.design.response_limits.velocity_peak_m_s": ("double", "gain design: peak slider velocity "
                                                          "relative to its floor of every ATMD (m/s)",
                                                          0.0, None),
    "specimen.design.response_limits.peak_factor": ("double", "gain design: peak / RMS assumed (1)",
                                                    1.0, None),
    "specimen.design.response_limits.ground_psd_m2_s3": ("double", "gain design: one-sided PSD of the white "
                                                         "design ground acceleration (m²/s³)", 0.0, None),
}

GAINS = {
    "gains.Ga": ("double", "phase-control gain Ga of Eq. 12 (N·s/m)"),
    "gains.ga": ("double", "phase-control gain ga of Eq. 12 (s): weight of the filtered acceleration"),
}


#: One ATMD block of the list form ``specimen.atmds.<name>.<key>`` (pcatmd_control.config.atmd_config).
ATMD_BLOCK: dict[str, tuple[str, str, float | None, float | None]] = {
    "floor": ("int", "floor (1..N) that carries this ATMD", 1, 10000),
    "target_mode": ("int", "mode (1-based) this ATMD is tuned to and its filter designed for", 1, 10000),
    "slider_mass_kg": SPECIMEN["specimen.atmd.slider_mass_kg"],
    "inertial_mass_kg": SPECIMEN["specimen.atmd.inertial_mass_kg"],
    "stiffness_n_per_m": SPECIMEN["specimen.atmd.stiffness_n_per_m"],
    "damping_n_s_per_m": SPECIMEN["specimen.atmd.damping_n_s_per_m"],
    "filter.sos": ("double[]", "this ATMD's filter as second-order sections [b0 b1 b2 1 a1 a2] x n, "
                   "flattened (1)", None, None),
    **{k.removeprefix("specimen."): v for k, v in SPECIMEN.items()
       if k.startswith("specimen.filter.design.")},
    **{k.removeprefix("specimen.atmd."): v for k, v in SPECIMEN.items()
       if k.startswith("specimen.atmd.limits.")},
}

ATMD = ParamSpec("atmd", "", "str",
                 "with a config that lists several ATMDs (specimen.atmds): the name of the one this "
                 "node serves (its floor, filter and gains); '' = the only one")


def _list_form_spec(name: str) -> tuple[str, str, float | None, float | None] | None:
    """The spec of a list-form key (``specimen.atmds.names``, ``specimen.atmds.<n>.<key>``,
    ``gains.<n>.Ga``/``.ga``), or None if ``name`` is not one."""
    if name == "specimen.atmds.names":
        return ("str[]", "names of the ATMDs of the list form, one block specimen.atmds.<name> each",
                None, None)
    parts = name.split(".", 3)
    if len(parts) == 4 and parts[:2] == ["specimen", "atmds"] and parts[3] in ATMD_BLOCK:
        kind, desc, lo, hi = ATMD_BLOCK[parts[3]]
        return kind, f"ATMD {parts[2]}: {desc}", lo, hi
    if len(parts) == 3 and parts[0] == "gains" and parts[2] in ("Ga", "ga"):
        kind, desc = GAINS[f"gains.{parts[2]}"]
        return kind, f"ATMD {parts[1]}: {desc}", 0.0, None
    return None


def specimen_specs(values: Mapping[str, Any], gains_retunable: bool = False) -> list[ParamSpec]:
    """Read-only specs for the specimen keys in ``values`` and the two gains (retunable on the
    controller, read-only elsewhere: only the controller uses them). The list form's keys
    (``specimen.atmds.*``, ``gains.<name>.Ga``/``.ga``) are read-only.

    Raises:
        ParameterError: a ``specimen.*`` key that is not part of the specimen tree.
    """
    out = []
    for name, default in values.items():
        listed = _list_form_spec(name)
        if listed is not None:
            kind, desc, lo, hi = listed
            out.append(ParamSpec(name, default, kind, desc, lo, hi))
            continue
        if not name.startswith("specimen."):
            continue
        if name not in SPECIMEN:
            hint = did_you_mean(name, SPECIMEN, quote="'")
            raise ParameterError(f"{name}: not a specimen parameter{hint}")
        kind, desc, lo, hi = SPECIMEN[name]
        out.append(ParamSpec(name, default, kind, desc, lo, hi))
    for name, (kind, desc) in GAINS.items():
        if name in values:
            note = "" if gains_retunable else " (used by phase_controller_node; not by this node)"
            out.append(ParamSpec(name, values[name], kind, desc + note, low=0.0,
                                 read_only=not gains_retunable))
    return out
