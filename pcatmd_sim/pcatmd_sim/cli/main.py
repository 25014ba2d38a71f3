"""``pcatmd`` -- one command, one subcommand per job.

Each subcommand lives in its own module exposing ``register(subparsers)``, which adds a parser
whose ``func(args) -> int`` runs the job. Modules are imported only for the subcommand used, so
``pcatmd records`` does not pay for rclpy. Bad input ends in one line on stderr, exit code 2:
argparse's own errors too (no usage block), and a file-system error (``OSError``) or a payload
that breaks its schema, wherever it surfaces. The entry point sets its own environment
(:mod:`pcatmd_sim.cli.environment`), so ``.venv/bin/pcatmd`` works without the ``./pcatmd``
wrapper.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from pcatmd_control.errors import PcatmdError

from pcatmd_msgs_json import SchemaError
from pcatmd_sim.cli.environment import prepare_environment

#: subcommand -> module that implements it.
COMMANDS: dict[str, str] = {
    "design": "pcatmd_sim.cli.design",
    "records": "pcatmd_sim.ground_motions.command",
    "simulate": "pcatmd_sim.cli.simulate",
    "experiment": "pcatmd_sim.cli.experiment",
    "analyze": "pcatmd_sim.cli.analyze",
    "benchmark": "pcatmd_sim.cli.benchmark",
    "bag": "pcatmd_sim.cli.bag",
    "faults": "pcatmd_sim.cli.faults",
    "baselines": "pcatmd_sim.cli.baselines",
    "study": "pcatmd_sim.cli.study",
}

HELP = {
    "design": "design the PCA-ATMD gains (discrete-time direct output feedback) and report",
    "records": "list the bundled ground motions, or plot one",
    "simulate": "offline time-history simulation (uncontrolled / passive / PCA-ATMD / LQR)",
    "experiment": "run the ROS 2 node set against the simulated shaking table, record bags",
    "analyze": "post-process experiment bags into RL1/RL2 tables and plots",
    "benchmark": "measure lock-step throughput, real-time latency and bag I/O",
    "bag": "bag tools: repair a bag a killed recorder left without index and metadata.yaml",
    "faults": "inject faults into short real-time runs and print what the system did",
    "baselines": "passive baselines tuned as well as the method (same device, optimal; slider mass only)",
    "study": "regenerate a section's tables and figures from scratch (tall: docs/tall_building.md)",
}


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a bad option is one line (``pcatmd simulate: error: ...``), exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        if message.endswith("expected one argument"):
            # argparse takes a value such as -inf or -1e3 for an option: say how to pass one.
            message += " (a value starting with '-' is given as --option=-value)"
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="pcatmd", description="PCA-ATMD design, simulation and ROS 2 experiments"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, module in COMMANDS.items():
        if wanted == name:
            try:
                importlib.import_module(module).register(sub)
            except ModuleNotFoundError as err:
                if not (err.name and module.startswith(err.name)):
                    raise
                sub.add_parser(name, help=HELP[name] + " (not available in this build)")
        else:
            sub.add_parser(name, help=HELP[name], add_help=False)
    return parser


def subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    """The parser of subcommand ``name`` (the top parser if there is none)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and name in action.choices:
            return action.choices[name]
    return parser


def refuse_empty_values(parser: argparse.ArgumentParser, argv: list[str]) -> None:
    """An empty string given for any option or path is refused, naming it: the commands read
    ``args.x or default``, so ``--config ''`` would silently run the default config, and
    ``--out ''`` (``Path('')`` is ``.``) write to the working directory. Leaving the option out
    gives its default."""
    for i, tok in enumerate(argv):
        if tok.startswith("--") and tok.endswith("=") and len(tok) > 3:
            name = tok[:-1]
        elif tok.strip() == "":
            prev = argv[i - 1] if i else ""
            name = prev if prev.startswith("--") and "=" not in prev else "a path or value"
        else:
            continue
        parser.error(f"{name}: must not be empty (leave the option out for its default)")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        prepare_environment()
    except PcatmdError as err:  # a bad PCATMD_NETWORK
        print(f"pcatmd: error: {_one_line(err)}", file=sys.stderr)
        return 2
    if argv[:1] in (["simulate"], ["baselines"]) and "numpy" not in sys.modules:
        # Its matrices are small (the specimen's closed loops have 16 states): OpenBLAS's second
        # thread, started when numpy loads, only spins -- half the command's CPU time (and
        # baselines' parent waits beside its workers, which keep one thread each).
        # Set before numpy loads, the only time OpenBLAS reads it; plant.offline.blas_threads_for
        # raises the count again for a large building.
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    parser = build_parser(argv)
    args, extra = parser.parse_known_args(argv)
    if extra:
        # An option the subcommand does not know is its error, pointing at its own --help (the top
        # parser would say "see pcatmd --help", which lists no subcommand's options).
        subparser(parser, args.command).error(f"unrecognized arguments: {' '.join(extra)}")
    refuse_empty_values(subparser(parser, args.command), argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.error(f"'{args.command}' is not available in this build")
    try:
        return int(func(args) or 0)
    except (PcatmdError, SchemaError) as err:
        print(f"pcatmd {args.command}: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except OSError as err:  # disk full, a file vanished under us: the environment, not a bug
        where = f"{err.filename}: " if getattr(err, "filename", None) else ""
        print(f"pcatmd {args.command}: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:  # Ctrl-C, or the launcher's SIGTERM/SIGHUP (stop_signals)
        from pcatmd_sim.experiment.stop_signals import exit_code

        print(f"pcatmd {args.command}: interrupted" + (f" ({err})" if str(err) else ""), file=sys.stderr)
        return exit_code(err)


def _one_line(err: Exception) -> str:
    return str(err).replace("\n", " ") or type(err).__name__


if __name__ == "__main__":
    sys.exit(main())
