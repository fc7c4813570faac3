"""Loader for the NASA TP-1538 F-16 aerodynamic tables (University of Minnesota layout).

The directory holds five axis files (ALPHA1, ALPHA2, BETA1, DH1, DH2; degrees) and the 43
tables of :data:`TABLE_SPECS`, named ``<NAME>_<AXIS>_<AXIS>..._<id>.dat``, whose values run
with the first named axis fastest (see ``../shared/aerodata/f16_tp1538/README.md``). The tables are never part
of the repository: :func:`resolve_data_dir` finds them from an explicit argument, else the
environment variable ``EQSCAN_AERODATA``, else ``../shared/aerodata/f16_tp1538`` beside the
repository root.

Every table is returned with its axes in the order of the file name, i.e. a table on
(ALPHA1, BETA1, DH1) is an array of shape (20, 19, 5) indexed ``[i_alpha, i_beta, i_dh]``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import re
import stat
from pathlib import Path

import numpy as np

ENV_VAR = "EQSCAN_AERODATA"
MAX_FILE_BYTES = 4 * 2**20      # the largest TP-1538 table is ~10 kB; configs are small too
#: The number syntax of the table files: optional sign, digits with an optional fraction,
#: optional exponent (no '_' separators, inf, nan or non-ASCII digits as float() takes).
NUMBER_RE = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?")
AXIS_NAMES = ("ALPHA1", "ALPHA2", "BETA1", "DH1", "DH2")

#: Table key in eqscan -> (file-name prefix, axes). Keys follow the README's build-up:
#: ``_lef`` = leading-edge flap at 0 deg, ``_a20``/``_r30`` = aileron 20 / rudder 30 deg,
#: ``q``/``p``/``r`` suffix = damping derivative, ``d..._lef`` = its LEF increment.
TABLE_SPECS: dict[str, tuple[str, tuple[str, ...]]] = {
    "cx": ("CX0120", ("ALPHA1", "BETA1", "DH1")),
    "cz": ("CZ0120", ("ALPHA1", "BETA1", "DH1")),
    "cm": ("CM0120", ("ALPHA1", "BETA1", "DH1")),
    "cy": ("CY0320", ("ALPHA1", "BETA1")),
    "cn": ("CN0120", ("ALPHA1", "BETA1", "DH2")),
    "cl": ("CL0120", ("ALPHA1", "BETA1", "DH2")),
    "cx_lef": ("CX0820", ("ALPHA2", "BETA1")),
    "cz_lef": ("CZ0820", ("ALPHA2", "BETA1")),
    "cm_lef": ("CM0820", ("ALPHA2", "BETA1")),
    "cy_lef": ("CY0820", ("ALPHA2", "BETA1")),
    "cn_lef": ("CN0820", ("ALPHA2", "BETA1")),
    "cl_lef": ("CL0820", ("ALPHA2", "BETA1")),
    "cy_r30": ("CY0720", ("ALPHA1", "BETA1")),
    "cn_r30": ("CN0720", ("ALPHA1", "BETA1")),
    "cl_r30": ("CL0720", ("ALPHA1", "BETA1")),
    "cy_a20": ("CY0620", ("ALPHA1", "BETA1")),
    "cn_a20": ("CN0620", ("ALPHA1", "BETA1")),
    "cl_a20": ("CL0620", ("ALPHA1", "BETA1")),
    "cy_a20_lef": ("CY0920", ("ALPHA2", "BETA1")),
    "cn_a20_lef": ("CN0920", ("ALPHA2", "BETA1")),
    "cl_a20_lef": ("CL0920", ("ALPHA2", "BETA1")),
    "cxq": ("CX1120", ("ALPHA1",)),
    "czq": ("CZ1120", ("ALPHA1",)),
    "cmq": ("CM1120", ("ALPHA1",)),
    "cyp": ("CY1220", ("ALPHA1",)),
    "cyr": ("CY1320", ("ALPHA1",)),
    "cnp": ("CN1220", ("ALPHA1",)),
    "cnr": ("CN1320", ("ALPHA1",)),
    "clp": ("CL1220", ("ALPHA1",)),
    "clr": ("CL1320", ("ALPHA1",)),
    "dcxq_lef": ("CX1420", ("ALPHA2",)),
    "dczq_lef": ("CZ1420", ("ALPHA2",)),
    "dcmq_lef": ("CM1420", ("ALPHA2",)),
    "dcyp_lef": ("CY1520", ("ALPHA2",)),
    "dcyr_lef": ("CY1620", ("ALPHA2",)),
    "dcnp_lef": ("CN1520", ("ALPHA2",)),
    "dcnr_lef": ("CN1620", ("ALPHA2",)),
    "dclp_lef": ("CL1520", ("ALPHA2",)),
    "dclr_lef": ("CL1620", ("ALPHA2",)),
    "dcnb": ("CN9999", ("ALPHA1",)),
    "dclb": ("CL9999", ("ALPHA1",)),
    "dcm": ("CM9999", ("ALPHA1",)),
    "eta_el": ("ETA", ("DH1",)),
}


class TableError(ValueError):
    """The aerodynamic table directory or one of its files is unusable."""


@dataclasses.dataclass(frozen=True)
class TableSet:
    """The TP-1538 tables as NumPy arrays (host data, converted to JAX by the spline fit).

    axes: axis name -> strictly increasing breakpoints in degrees.
    tables: key of :data:`TABLE_SPECS` -> array shaped like its axes (first axis first).
    sha256: hash over the file names and bytes, for provenance.
    directory: where the files were read.
    """

    axes: dict[str, np.ndarray]
    tables: dict[str, np.ndarray]
    sha256: str
    directory: str


def _repo_root() -> Path:
    return Path(__file__).resolve().parents[2]


def resolve_data_dir(data_dir: str | os.PathLike | None = None) -> Path:
    """The table directory: ``data_dir``, else ``$EQSCAN_AERODATA``, else the shared fallback.

    The fallback is ``../shared/aerodata/f16_tp1538`` relative to the repository root (so
    a checkout beside ``shared/`` works as it is). Raises :class:`TableError` naming every
    place that was looked at when none exists.
    """
    if data_dir is not None and str(data_dir) != "":
        candidates = [("argument", Path(data_dir))]
    elif os.environ.get(ENV_VAR):
        candidates = [(f"${ENV_VAR}", Path(os.environ[ENV_VAR]))]
    else:
        candidates = [("fallback", _repo_root().parent / "shared" / "aerodata" / "f16_tp1538"),
                      ("fallback (cwd)", Path.cwd().parent / "shared" / "aerodata" / "f16_tp1538")]
    for _, path in candidates:
        if path.is_dir():
            return path.resolve()
    looked = "; ".join(f"{how}: {path}" for how, path in candidates)
    raise TableError(f"aerodynamic table directory not found (looked at {looked}); "
                     f"pass it explicitly, set {ENV_VAR}, or set aero.data_dir in the config")


def regular_file_problem(path: Path, what: str) -> str | None:
    """Why ``path`` is not a readable regular file (missing, unreadable, a directory, a FIFO
    or device), as "<what> ..." text; None when it is one. Looks only at ``stat``."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return f"{what} not found"
    except OSError as exc:
        return f"cannot read the {what} ({exc.strerror})"
    if not stat.S_ISREG(mode):
        return f"{what} is " + ("a directory" if stat.S_ISDIR(mode) else "not a regular file")
    return None


def read_text_limited(path: Path, what: str = "table file",
                      max_bytes: int = MAX_FILE_BYTES) -> str:
    """The UTF-8 text of the regular file ``path``, at most ``max_bytes`` long.

    One :class:`TableError` for a missing, non-regular (directory, FIFO, device),
    unreadable, too large or non-UTF-8 (UTF-16, binary) file; nothing is read from a
    FIFO or device, and never more than ``max_bytes + 1`` bytes.
    """
    path = Path(path)
    problem = regular_file_problem(path, what)
    if problem:
        raise TableError(f"{path}: {problem}")
    try:
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise TableError(f"{path}: cannot read the {what} ({exc.strerror})") from None
    if len(data) > max_bytes:
        raise TableError(f"{path}: {what} larger than {max_bytes} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise TableError(f"{path}: {what} is not UTF-8 text (byte {exc.start}: "
                         f"{data[exc.start:exc.start + 1]!r}); binary or UTF-16?") from None


def _parse_numbers(path: Path) -> np.ndarray:
    text = read_text_limited(path)
    values = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        for match in re.finditer(r"\S+", line):
            token = match.group(0)
            try:
                value = float(token)
            except ValueError:
                value = None
            if value is None or (math.isfinite(value) and not NUMBER_RE.fullmatch(token)):
                raise TableError(f"{path}: unparsable token {token!r} at line {line_no}, "
                                 f"column {match.start() + 1} (expected a number like "
                                 f"-0.1837, +5.0 or 1e-3)")
            if not math.isfinite(value):
                raise TableError(f"{path}: non-finite value {token!r} at line {line_no}, "
                                 f"column {match.start() + 1}")
            values.append(value)
    return np.asarray(values, dtype=np.float64)


def _find_files(directory: Path) -> dict[str, Path]:
    """Map 'ALPHA1' and table prefixes (e.g. 'CX0120') to the one file that carries each;
    a :class:`TableError` lists the candidates where several files match."""
    found: dict[str, list[Path]] = {}
    for path in sorted(directory.glob("*.dat")):
        key = path.stem if path.stem in AXIS_NAMES else path.stem.split("_")[0]
        found.setdefault(key, []).append(path)
    prefixes = set(AXIS_NAMES) | {p for p, _ in TABLE_SPECS.values()}
    several = {k: v for k, v in found.items() if k in prefixes and len(v) > 1}
    if several:
        listing = "; ".join(f"{k}: {', '.join(repr(p.name) for p in v)}"
                            for k, v in sorted(several.items()))
        raise TableError(f"{directory}: more than one file for a table ({listing}); "
                         f"keep exactly one file per table")
    return {k: v[0] for k, v in found.items()}


def _expected_name(prefix: str, axes: tuple[str, ...]) -> str:
    return f"{prefix}_{'_'.join(axes)}_*.dat"


def load_tables(data_dir: str | os.PathLike | None = None) -> TableSet:
    """Read, check and return every TP-1538 table (see :func:`resolve_data_dir`).

    Checks, each with its own :class:`TableError`: missing files (all listed, with the
    directory), an unparsable or non-finite token (file, line, column), a wrong number of
    values (file, expected, found), a non-increasing axis, and a table whose file name
    names other axes than expected.
    """
    directory = resolve_data_dir(data_dir)
    files = _find_files(directory)
    missing = [f"{a}.dat" for a in AXIS_NAMES if a not in files]
    missing += [_expected_name(p, ax) for p, ax in TABLE_SPECS.values() if p not in files]
    if missing:
        raise TableError(f"{directory}: missing {len(missing)} table file(s): {', '.join(missing)}")

    axes = {}
    for name in AXIS_NAMES:
        values = _parse_numbers(files[name])
        if values.size < 2 or np.any(np.diff(values) <= 0):
            raise TableError(f"{files[name]}: axis {name} must be strictly increasing with at "
                             f"least 2 values, got {values.tolist()}")
        axes[name] = values

    digest = hashlib.sha256()
    for name in AXIS_NAMES:
        digest.update(files[name].name.encode() + read_text_limited(files[name]).encode())
    tables = {}
    for key, (prefix, table_axes) in TABLE_SPECS.items():
        path = files[prefix]
        named_axes = tuple(t for t in path.stem.split("_")[1:] if t in AXIS_NAMES)
        if named_axes != table_axes:
            raise TableError(f"{path}: expected axes {table_axes} in the file name, "
                             f"found {named_axes}")
        values = _parse_numbers(path)
        shape = tuple(axes[a].size for a in table_axes)
        if values.size != math.prod(shape):
            raise TableError(f"{path}: expected {math.prod(shape)} values "
                             f"({' x '.join(f'{a}={axes[a].size}' for a in table_axes)}), "
                             f"found {values.size}")
        tables[key] = values.reshape(shape, order="F")
        digest.update(path.name.encode() + read_text_limited(path).encode())
    return TableSet(axes=axes, tables=tables, sha256=digest.hexdigest(), directory=str(directory))
