"""The one way the tools read a file a user names, and the one YAML loader.

Every file a command reads on a user's behalf -- a config or gains file, a record (AT2, HDF5),
a bag's ``metadata.yaml`` and storage file, a design-cache entry -- is read here:

* only if it is a regular file: a directory, FIFO, socket or device (``/dev/zero``,
  ``/dev/stdin``) is one :class:`ConfigError` line naming the file, never a read that blocks
  forever or fills memory. The file is opened with ``O_NONBLOCK`` and checked with ``fstat`` on
  the open descriptor, so opening a FIFO does not wait for a writer and a path swapped between a
  check and the read cannot slip through;
* with a size cap (:data:`TEXT_CAP_BYTES` for text, a caller's cap for binary storage): at most
  cap + 1 bytes are read, so a file that grows while read (or lies about its size) is refused too.

YAML is parsed by :func:`load_yaml`: PyYAML's safe loader, numbers read as ROS 2's parameter
parser reads them, and a key given twice in one mapping refused at its line (PyYAML would keep the
last one silently; rcl_yaml_param_parser keeps the last one too, so a duplicated ``floor:`` would
run a different ATMD floor than the one the reader sees first).
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path
from typing import Any

import yaml

from pcatmd_control.errors import ConfigError

#: Largest text file (config, gains, metadata.yaml, AT2, JSON) read: 16 MiB. The largest bundled
#: AT2 record is under 1 MiB and a config under 10 kB; 16 MiB is a typo's or a device's size.
TEXT_CAP_BYTES = 16 * 1024 * 1024

#: Largest bag storage file or HDF5 record file read: 4 GiB (a 200 Hz run of hours is < 1 GiB).
BINARY_CAP_BYTES = 4 * 1024 * 1024 * 1024


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "not a regular file"


def _open_regular(p: Path, what: str) -> tuple[int, int]:
    """(descriptor, size) of ``p`` opened for reading, refused unless a regular file."""
    try:  # a socket cannot be opened at all: name it by its kind, not by the open's errno
        mode = os.stat(p).st_mode
    except OSError:
        mode = None
    if mode is not None and not stat.S_ISREG(mode):
        _refuse_kind(p, what, mode)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such {what}") from None
    except PermissionError:
        raise ConfigError(f"{p}: cannot read the {what} (permission denied)") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, expected a {what}") from None
    except OSError as err:
        raise ConfigError(f"{p}: cannot read the {what} ({err.strerror or err})") from None
    st = os.fstat(fd)  # the file opened, checked again (the path may have been swapped)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        _refuse_kind(p, what, st.st_mode)
    return fd, st.st_size


def _refuse_kind(p: Path, what: str, mode: int) -> None:
    tail = "" if stat.S_ISDIR(mode) else ", which is read only from a regular file"
    raise ConfigError(f"{p}: is {_kind(mode)}, expected a {what}{tail}")


def check_regular_file(path: str | Path, what: str, cap: int = BINARY_CAP_BYTES) -> Path:
    """``path`` if it is a readable regular file of at most ``cap`` bytes (for readers that open
    the file themselves: HDF5, rosbag2 storage); else one :class:`ConfigError` line."""
    p = Path(path)
    fd, size = _open_regular(p, what)
    os.close(fd)
    if size > cap:
        raise ConfigError(f"{p}: {size} bytes, larger than the {cap} bytes a {what} may have")
    return p


def read_capped_bytes(path: str | Path, what: str, cap: int = TEXT_CAP_BYTES) -> bytes:
    """The bytes of the regular file ``path``, at most ``cap`` of them; a special file, a missing
    or unreadable one, or a larger one is one :class:`ConfigError` line naming the file."""
    p = Path(path)
    fd, size = _open_regular(p, what)
    try:
        if size > cap:
            raise ConfigError(f"{p}: {size} bytes, larger than the {cap} bytes a {what} may have")
        chunks: list[bytes] = []
        total = 0
        while total <= cap:
            try:
                chunk = os.read(fd, min(1 << 20, cap + 1 - total))
            except OSError as err:
                raise ConfigError(f"{p}: cannot read the {what} ({err.strerror or err})") from None
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > cap:
            raise ConfigError(f"{p}: larger than the {cap} bytes a {what} may have (it grew while read)")
        return b"".join(chunks)
    finally:
        os.close(fd)


def read_text(path: str | Path, what: str, cap: int = TEXT_CAP_BYTES, encoding: str = "utf-8",
              hint: str = "") -> str:
    """The text of the regular file ``path`` (:func:`read_capped_bytes`), decoded; a file that is
    not text in ``encoding`` is one line naming the first bad byte. ``hint`` (e.g. "a ROS 2
    parameter .yaml file") follows ``what`` in the messages."""
    raw = read_capped_bytes(path, what + (f" ({hint})" if hint else ""), cap)
    try:
        return raw.decode(encoding)
    except UnicodeDecodeError as err:
        raise ConfigError(f"{Path(path)}: not a text file (byte {err.start} is not UTF-8); expected a {what}"
                          + (f" ({hint})" if hint else "")) from None


# --- YAML --------------------------------------------------------------------------------------
class DuplicateKeyError(yaml.constructor.ConstructorError):
    """A mapping gives one key twice (reported with its line)."""


class UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, reading plain scalars as ROS 2's parameter parser does where the two
    differ on numbers (YAML 1.1 takes ``3e-4``, ``1e5`` and ``1.5e4`` for strings,
    rcl_yaml_param_parser's ``strtod`` for doubles; a quoted "3e-4" stays a string), and refusing
    a key given twice in one mapping."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, yaml.MappingNode):
            # The keys written in this mapping, before merge keys (<<) add theirs: a merged key may
            # be overridden, which is what a merge is for.
            seen: dict[Any, Any] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    hash(key)
                except TypeError:
                    continue  # the base class names an unhashable key
                if key in seen:
                    first = seen[key]
                    raise DuplicateKeyError(
                        None, None,
                        f"key {key!r} given twice in one mapping (lines {first.line + 1} and "
                        f"{key_node.start_mark.line + 1}); give each key once",
                        key_node.start_mark)
                seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep=deep)


UniqueKeyLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def load_yaml(text: str) -> Any:
    """``text`` as YAML through :class:`UniqueKeyLoader` (raises ``yaml.YAMLError``, or
    ``ValueError``/``TypeError``/``RecursionError``/``OverflowError`` for a few malformed scalars)."""
    return yaml.load(text, Loader=UniqueKeyLoader)


def yaml_error_line(err: BaseException) -> str:
    """One line saying why a YAML text did not load (for a ``<file>: not valid YAML (...)``)."""
    if isinstance(err, DuplicateKeyError):
        return str(err.problem)
    if isinstance(err, yaml.YAMLError):
        text = str(err)
        return text.splitlines()[0] if text else type(err).__name__
    return f"{type(err).__name__}: {err}".splitlines()[0]


def read_yaml(path: str | Path, what: str, hint: str = "") -> Any:
    """The YAML document of the regular file ``path`` (capped, unique keys); a file that does not
    parse is one :class:`ConfigError` line ``<file>: not valid YAML (<why>)``."""
    text = read_text(path, what, hint=hint)
    try:
        return load_yaml(text)
    except (yaml.YAMLError, ValueError, TypeError, RecursionError, OverflowError) as err:
        raise ConfigError(f"{Path(path)}: not valid YAML ({yaml_error_line(err)})") from None
