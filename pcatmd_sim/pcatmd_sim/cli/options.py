"""Checks of command-line values shared by the commands: each bad value is one
:class:`PcatmdError` line naming the option, raised before any work starts."""

from __future__ import annotations

import argparse
import re

from pcatmd_control.config.output_dir import check_output_dir
from pcatmd_control.errors import PcatmdError

from pcatmd_sim.text import shell_quote, shown_path

__all__ = ["check_namespace", "check_noise_seed", "check_output_dir", "shell_quote", "shown_path"]


#: ROS 2 int64 parameters carry the seed to plant_node; numpy takes any non-negative integer.
MAX_NOISE_SEED = 2**63 - 1


def check_noise_seed(seed: int | None, option: str = "--noise-seed") -> None:
    """A seed is a whole number in 0 .. 2**63 - 1 (numpy's SeedSequence; a ROS int64 parameter).

    ``simulate`` and ``experiment`` call this, so both refuse ``-1`` the same way (the plant
    node would otherwise read -1 as "no noise")."""
    if seed is None:
        return
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise PcatmdError(f"{option}: expected a whole number >= 0, got {seed!r}")
    if not 0 <= seed <= MAX_NOISE_SEED:
        raise PcatmdError(f"{option}: must be a whole number in 0..{MAX_NOISE_SEED}, got {seed} "
                          "(use --no-noise for a noise-free accelerometer)")


_NS_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def check_namespace(ns: str, option: str = "--namespace") -> str:
    """A ROS 2 namespace (rcl's rules): ``/`` or ``/token[/token...]``, tokens of letters, digits
    and ``_`` not starting with a digit; no ``//``, no trailing ``/``. A leading ``/`` is added.
    Returns the absolute namespace; a bad one names the character and its position."""
    if ns == "":
        raise PcatmdError(f"{option}: must not be empty (use / for the root namespace)")
    full = ns if ns.startswith("/") else "/" + ns
    shift = len(full) - len(ns)
    for i, ch in enumerate(full):
        if not (ch.isascii() and (ch.isalnum() or ch in "_/")):
            raise PcatmdError(f"{option}: {ns!r} has {ch!r} at position {i - shift + 1}: a ROS namespace "
                              "holds only letters, digits, '_' and '/'")
    if full == "/":
        return full
    if "//" in full:
        raise PcatmdError(f"{option}: {ns!r} has '//' at position {full.index('//') - shift + 1}: "
                          "empty namespace tokens are not allowed")
    if full.endswith("/"):
        raise PcatmdError(f"{option}: {ns!r} ends with '/': drop the trailing slash")
    for token in full[1:].split("/"):
        if not _NS_TOKEN.fullmatch(token):
            raise PcatmdError(f"{option}: {ns!r}: token {token!r} starts with a digit; ROS name tokens "
                              "must start with a letter or '_'")
    if len(full) > 200:
        raise PcatmdError(f"{option}: {len(full)} characters; keep a namespace under 200 "
                          "(ROS 2 topic names are limited to 255 in all)")
    return full


def add_allow_limit_violations(parser: argparse.ArgumentParser) -> None:
    """``--allow-limit-violations``, one meaning for every command that judges a run."""
    parser.add_argument("--allow-limit-violations", action="store_true",
                        help="exit 0 even when a run failed (an interlock fired, a limit was exceeded, "
                             "the loop went unstable); the failure lines are still printed. Default: exit 4")
