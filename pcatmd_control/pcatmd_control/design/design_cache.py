"""A small on-disk cache of design results (the robust phase gains, the matched LQR's K), keyed by
the specimen's content and the code that designs them. Pure: no rclpy, no scipy.

Why: ``pcatmd simulate`` and ``pcatmd experiment`` run with gains designed for the specimen
(:func:`pcatmd_control.design.gains.design_gains`, robust by default). That design is about
0.4 s of CPU on the paper specimen and pulls in ``scipy.optimize`` (another 0.3 s of import),
about two thirds of ``simulate --record all``. The result depends only on the specimen
and the code, so it is computed once and read back afterwards.

Key: SHA-256 of (what was designed, the specimen's canonical content -- every field of the
:class:`~pcatmd_control.config.specimen.Specimen` dataclass tree, floats exactly (``float.hex``), arrays
by dtype, shape and bytes -- any extra inputs such as the gains an LQR is matched to,
:func:`code_version`: the bytes of every ``.py`` of this package plus the numpy / scipy / Python
versions, and the BLAS kernels (:func:`pcatmd_control.model.blas.blas_configuration`)). So editing the
config file, the bundled building, or any design code misses the cache; nothing needs to be
cleared by hand.

Why the BLAS kernels are in the key: every design runs on one BLAS thread, so one machine gives
the same gains run after run, but two kernels (``OPENBLAS_CORETYPE=Haswell`` against SkylakeX)
round differently, and where J is flat at its minimum that moves the optimum: the nominal
paper-specimen Ga by 1.2e-6 relative while J agrees to 3e-15 (measured). No polish on J can
settle digits that J does not determine, so instead of one entry whose digits depend on which
process wrote it first, each kernel has its own entry, reproducible on that kernel.

A value of a type the fingerprint does not know makes the call compute without the cache (never
a key that could ignore part of the input).

Where: ``$PCATMD_CACHE_DIR`` when set (``PCATMD_CACHE_DIR=off`` turns the cache off), else
``$XDG_CACHE_HOME/pcatmd``, else ``~/.cache/pcatmd``; one JSON file per key under ``design-v1/``,
written atomically (temp file + rename, so parallel runs never see half a file). A file that
cannot be read back -- not JSON, another key, a value that fails its check -- is ignored with a
one-line warning and replaced; a cache directory that cannot be written costs only the speed
(one warning).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

if TYPE_CHECKING:  # the specimen module imports this one (a function-local import) to fingerprint
    from pcatmd_control.config.specimen import Specimen
    from pcatmd_control.model.complete_model import PhaseGains

from pcatmd_control.config.input_files import read_text

FORMAT = "pcatmd design cache v1"
SUBDIR = "design-v1"
OFF_WORDS = ("off", "0", "no", "false")

T = TypeVar("T")


class FingerprintError(TypeError):
    """A value whose content the fingerprint cannot encode exactly (the cache is then skipped)."""


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def cache_dir() -> Path | None:
    """The cache directory (not created here), or None when ``PCATMD_CACHE_DIR=off``."""
    env = os.environ.get("PCATMD_CACHE_DIR")
    if env is not None:
        if env.strip().lower() in OFF_WORDS or env.strip() == "":
            return None
        return Path(env) / SUBDIR
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "pcatmd" / SUBDIR


def _encode(obj: Any, h: Any) -> None:
    """Feed an exact, type-tagged encoding of ``obj`` into the hash ``h``."""
    from pcatmd_control.filter.iir_filter import IirFilter

    if obj is None or isinstance(obj, bool):
        h.update(f"<{obj!r}>".encode())
    elif isinstance(obj, int | np.integer):
        h.update(f"i{int(obj)};".encode())
    elif isinstance(obj, float | np.floating):
        h.update(f"f{float(obj).hex()};".encode())
    elif isinstance(obj, str):
        b = obj.encode()
        h.update(f"s{len(b)}:".encode() + b)
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        h.update(f"a{a.dtype.str}{a.shape}:".encode() + a.tobytes())
    elif isinstance(obj, tuple | list):
        h.update(f"l{len(obj)}[".encode())
        for x in obj:
            _encode(x, h)
        h.update(b"]")
    elif isinstance(obj, dict):
        h.update(f"d{len(obj)}{{".encode())
        for k in sorted(obj, key=repr):
            _encode(k, h)
            _encode(obj[k], h)
        h.update(b"}")
    elif isinstance(obj, IirFilter):
        # The coefficients only: the running state (registers) is not part of the design input.
        h.update(b"IirFilter(")
        _encode(obj.sos, h)
        h.update(b")")
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        cls = type(obj)
        h.update(f"D{cls.__module__}.{cls.__qualname__}(".encode())
        for f in dataclasses.fields(obj):
            _encode(f.name, h)
            _encode(getattr(obj, f.name), h)
        h.update(b")")
    else:
        raise FingerprintError(f"cannot fingerprint a {type(obj).__qualname__}")


def fingerprint(*parts: Any) -> str:
    """SHA-256 (hex) of the exact content of ``parts`` (raises :class:`FingerprintError`)."""
    h = hashlib.sha256()
    for p in parts:
        _encode(p, h)
    return h.hexdigest()


_CODE_VERSION: str | None = None


def code_version() -> str:
    """SHA-256 of every ``.py`` file of this package (sorted by path), numpy's version and
    scipy's ``version.py`` (read, not imported: this must stay cheap on the cached path) and the
    Python version: any change to the design code or its numerical libraries gives new keys."""
    global _CODE_VERSION
    if _CODE_VERSION is None:
        h = hashlib.sha256()
        root = Path(__file__).resolve().parents[1]  # the whole package, not only design/
        for path in sorted(root.rglob("*.py")):
            h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
        h.update(f"numpy {np.__version__}; python {sys.version}; scipy ".encode() + _scipy_version_file())
        _CODE_VERSION = h.hexdigest()
    return _CODE_VERSION


def _blas() -> str:
    from pcatmd_control.model.blas import blas_configuration

    return blas_configuration()


def _scipy_version_file() -> bytes:
    import importlib.util

    spec = importlib.util.find_spec("scipy")
    for loc in (spec.submodule_search_locations or []) if spec else []:
        version_py = Path(loc) / "version.py"
        if version_py.is_file():
            return version_py.read_bytes()
    return b"absent"


def cached(kind: str, key_parts: tuple[Any, ...], compute: Callable[[], T],
           encode: Callable[[T], Any], decode: Callable[[Any], T],
           warn: Callable[[str], None] = _stderr) -> tuple[T, Path | None]:
    """``compute()``, or its stored result for the same ``kind``, ``key_parts`` and code.

    ``encode`` turns a result into JSON-able data, ``decode`` back (raising ValueError, KeyError or
    TypeError on anything it does not accept). Returns ``(result, path)``: ``path`` is the cache
    file the result was read from, None when it was computed here.
    """
    directory = cache_dir()
    if directory is None:
        return compute(), None
    try:
        key = fingerprint(kind, key_parts, code_version(), _blas())
    except FingerprintError:
        return compute(), None
    path = directory / f"{kind}-{key[:32]}.json"
    if path.exists():
        try:
            doc = json.loads(read_text(path, "design cache file"))  # a ConfigError is a ValueError
            if not isinstance(doc, dict) or doc.get("format") != FORMAT or doc.get("key") != key:
                raise ValueError("not this entry (format or key differ)")
            return decode(doc["value"]), path
        except (OSError, ValueError, KeyError, TypeError, RecursionError) as err:
            # RecursionError: json's decoder on a file of deeply nested brackets.
            warn(f"pcatmd: ignoring the unreadable design cache file {path} ({err}); designing afresh")
    value = compute()
    doc = {"format": FORMAT, "kind": kind, "key": key, "value": encode(value)}
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{kind}-", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as out:
                json.dump(doc, out)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as err:
        warn(f"pcatmd: could not write the design cache {path} ({err}); the next run designs again")
    return value, None


def finite_float(x: Any, what: str) -> float:
    """``x`` as a finite float, or ValueError (used by the decoders: a cache file is untrusted)."""
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise ValueError(f"{what}: not a finite number ({x!r})")
    return float(x)


# --- the two results the commands cache ---------------------------------------------------------
def designed_gains(specimen: Specimen, design: Callable[[], tuple[PhaseGains, ...]] | None = None,
                   warn: Callable[[str], None] = _stderr,
                   check: Callable[[tuple[PhaseGains, ...]], None] | None = None,
                   kind: str | None = None,
                   ) -> tuple[tuple[PhaseGains, ...], Path | None]:
    """Every ATMD's gains of the default (robust) design of ``specimen``, from the cache or from
    ``design`` (default :func:`pcatmd_control.design.gains.design_gains`); and the cache
    file they came from.
    A design that fails raises as the design does and is not cached. ``check`` (raising
    ValueError) is applied to gains read from the cache: an entry that fails it is ignored with
    the warning and replaced, as any unreadable one (a file that held unstable gains would
    otherwise stop every later run with "unstable gains" and never be redesigned). ``kind``
    names the design (default: ``"phase_gains"`` for one ATMD, ``"decentralised_gains"`` for
    several, the two strategies of :func:`pcatmd_control.design.gains.design_gains`), so
    two designs of one specimen never share an entry."""
    from pcatmd_control.model.complete_model import PhaseGains

    def compute() -> tuple[PhaseGains, ...]:
        from pcatmd_control.design.progress import reporting_unless_active, stage

        # A design run by simulate / experiment says where it is, as `pcatmd design` does.
        with reporting_unless_active("pcatmd: designing the gains"), stage("robust design"):
            if design is not None:
                return tuple(design())
            from pcatmd_control.design.gains import design_gains

            return tuple(design_gains(specimen).all_gains)

    def decode(v: Any) -> tuple[PhaseGains, ...]:
        n = specimen.system.n_atmds
        if not isinstance(v, list) or len(v) != n:
            raise ValueError(f"gains: expected a list of {n} (one per ATMD)")
        out = tuple(PhaseGains(Ga=finite_float(g["Ga"], "Ga"), ga=finite_float(g["ga"], "ga")) for g in v)
        if any(g.Ga <= 0 or g.ga <= 0 for g in out):
            raise ValueError("gains: a designed gain is not positive")
        if check is not None:
            check(out)
        return out

    if kind is None:
        kind = "phase_gains" if specimen.system.n_atmds == 1 else "decentralised_gains"
    return cached(kind, (specimen,), compute,
                  lambda gs: [{"Ga": g.Ga, "ga": g.ga} for g in gs], decode, warn)


def matched_lqr_gain(specimen: Specimen, gains: tuple[PhaseGains, ...], shape: tuple[int, int],
                     compute: Callable[[], tuple[np.ndarray, float]],
                     warn: Callable[[str], None] = _stderr,
                     check: Callable[[np.ndarray], None] | None = None,
                     kind: str = "matched_lqr",
                     ) -> tuple[tuple[np.ndarray, float], Path | None]:
    """``(K, q_scale)`` of :func:`pcatmd_control.design.lqr.matched_lqr` for ``specimen`` at the PCA-ATMD
    ``gains`` (one ``(Ga, ga)`` per ATMD), from the cache or ``compute()``; ``shape`` is K's (ATMDs ×
    structure states). One kind for any number of ATMDs: the full-state LQR driving every ATMD,
    keyed on the specimen and the gains as the gains are on the specimen. ``check`` (raising
    ValueError) is applied to a K read from the cache, as in :func:`designed_gains`: a finite K of
    the right shape can still be one that does not stabilise the structure, and would run as "the
    LQR" without a word."""

    def decode(v: Any) -> tuple[np.ndarray, float]:
        K = np.array(v["K"], dtype=float)
        if K.shape != tuple(shape) or not np.all(np.isfinite(K)):
            raise ValueError(f"K: expected a finite {shape[0]}x{shape[1]} array")
        if check is not None:
            check(K)
        return K, finite_float(v["q_scale"], "q_scale")

    return cached(kind, (specimen, tuple(gains)), compute,
                  lambda r: {"K": np.atleast_2d(r[0]).tolist(), "q_scale": float(r[1])}, decode, warn)
