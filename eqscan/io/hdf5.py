"""Self-describing HDF5 results: atomic files, netCDF-compatible variables, readers.

Every variable carries ``units`` and ``long_name``; coordinates are HDF5 dimension
scales, so ``xarray.open_dataset(path, group=..., engine="h5netcdf")`` sees named
dimensions and coordinates. Booleans are not valid netCDF, so masks and status codes
are ``uint8`` with CF ``flag_values`` / ``flag_meanings``. The readers need only h5py
and numpy, not eqscan's model.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import os
import re
import tempfile
import zlib
from collections.abc import Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from eqscan._devices import usable_cpus

#: CF conventions the files follow, and the version of eqscan's own layout (``/scan``,
#: ``/continuation``, ``/multistart``): the major number changes when a reader of the
#: previous layout would misread a file. Both are root attributes of every result file.
CONVENTIONS = "CF-1.10"
SCHEMA_VERSION = "1.0"

# Attributes that h5py / netCDF use to implement dimension scales; hidden by the readers.
_SCALE_ATTRS = {"DIMENSION_LIST", "REFERENCE_LIST", "CLASS", "NAME",
                "_Netcdf4Dimid", "_Netcdf4Coordinates", "_nc3_strict"}


def _fsync_dir(directory: Path) -> None:
    """Make a rename durable (POSIX); harmless no-op where directories cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _umask_mode(mode: int = 0o666) -> int:
    """``mode`` less the process umask: what ``open(..., "w")`` would have given the file.

    The umask is read from /proc/self/status where there is one (Linux), since setting it
    to read it back would briefly change it for every thread.
    """
    try:
        with open("/proc/self/status") as fh:
            umask = next(int(line.split()[1], 8) for line in fh if line.startswith("Umask:"))
    except (OSError, StopIteration, ValueError, IndexError):
        umask = os.umask(0o022)
        os.umask(umask)
    return mode & ~umask


@contextlib.contextmanager
def atomic_h5(path: str | os.PathLike, *, overwrite: bool = False) -> Iterator[h5py.File]:
    """Yield an h5py.File on a temporary file beside ``path``; move it into place on success.

    On any exception (KeyboardInterrupt included) the temporary file is removed and an
    existing file at ``path`` is left untouched. Readers never see a half-written file.

    HDF5 builds the file in memory and it reaches the disk in one plain write: a full
    disk is then one ``OSError`` (ENOSPC), where HDF5 writing to disk itself raised a
    cascade of errors from its half-flushed state (and once crashed the process).
    """
    target = Path(path)
    _check_target(target, overwrite)
    image = io.BytesIO()
    h5 = h5py.File(image, "w")
    try:
        yield h5
        h5.flush()
    finally:
        h5.close()
    atomic_write_bytes(target, image.getbuffer(), overwrite=overwrite)


def _check_target(target: Path, overwrite: bool) -> None:
    if target.exists() and not overwrite:
        raise FileExistsError(f"{target} already exists; pass --overwrite to replace it")
    if not target.parent.is_dir():
        raise FileNotFoundError(f"{target}: directory {target.parent} does not exist")


def atomic_write_bytes(path: str | os.PathLike, data, *, overwrite: bool = False) -> None:
    """Write ``data`` (bytes-like) to a temporary file beside ``path``, fsync, rename into
    place; on any exception the temporary file is removed and ``path`` left untouched."""
    target = Path(path)
    _check_target(target, overwrite)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.tmp", dir=target.parent or ".")
    os.fchmod(fd, _umask_mode())  # mkstemp makes 0600; a result is meant to be shared
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        with open(tmp, "rb+") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        if target.exists() and not overwrite:  # appeared while we were writing
            raise FileExistsError(f"{target} already exists; pass --overwrite to replace it")
        os.replace(tmp, target)
        _fsync_dir(target.parent)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


# ----------------------------------------------------------------------------- attributes

def _attr_value(value: Any) -> Any:
    """Map a Python value onto a netCDF-friendly attribute value."""
    if value is None:
        return "none"
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (str, int, float, np.integer, np.floating)):
        return value
    if isinstance(value, np.ndarray) and value.dtype.kind in "iuf":
        return value
    if isinstance(value, (list, tuple)) and value:
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            return np.asarray(value)
        if all(isinstance(v, str) for v in value):
            return list(value)
    return json.dumps(value, sort_keys=True, default=str)


def set_attrs(obj: h5py.HLObject, attrs: Mapping[str, Any]) -> None:
    """Write attributes: str/number as is, bool as 0/1, None as "none", dicts as JSON."""
    for key, value in attrs.items():
        obj.attrs[key] = _attr_value(value)


def write_json_attr(obj: h5py.HLObject, name: str, value: Any) -> None:
    """Store ``value`` (JSON-serialisable) as a JSON string attribute."""
    obj.attrs[name] = json.dumps(value, sort_keys=True)


def read_json_attr(obj: h5py.HLObject, name: str) -> Any:
    """Inverse of :func:`write_json_attr`."""
    return json.loads(_decode_attr(obj.attrs[name]))


def write_config(root: h5py.Group, config_toml: str, config_tree: Mapping) -> None:
    """Store the resolved configuration on ``root`` as ``config_toml`` and ``config_json``.

    The caller serialises (``eqscan.config.config_to_toml`` and
    ``eqscan._settings.settings_to_dict``), so this layer knows no configuration schema;
    ``config_toml`` can be saved to a file and loaded again with
    :func:`eqscan.config.load_config`.
    """
    if not isinstance(config_toml, str) or not isinstance(config_tree, Mapping):
        raise TypeError(f"write_config(root, config_toml: str, config_tree: Mapping): got "
                        f"{type(config_toml).__name__}, {type(config_tree).__name__}; serialise "
                        f"a settings object with config_to_toml and settings_to_dict first")
    root.attrs["config_toml"] = config_toml
    write_json_attr(root, "config_json", dict(config_tree))


def read_config(path_or_group: str | os.PathLike | h5py.Group) -> dict:
    """The resolved configuration stored by :func:`write_config`, as a nested dict."""
    with _opened(path_or_group) as group:
        return read_json_attr(group.file, "config_json")


# ----------------------------------------------------------------------------- writers

def _resolve_scale(group: h5py.Group, dim: str) -> h5py.Dataset:
    """Find the dimension scale ``dim`` in ``group`` or an enclosing group (netCDF scoping)."""
    g = group
    while True:
        obj = g.get(dim)
        if isinstance(obj, h5py.Dataset) and obj.is_scale:
            return obj
        if g.name == "/":
            raise KeyError(f"{group.name}: no dimension scale named {dim!r}; "
                           f"create it with make_dimension first")
        g = g.parent


def _attach_dims(ds: h5py.Dataset, dims: tuple[str, ...] | None) -> None:
    if dims is None:
        return
    dims = tuple(dims)
    if len(dims) != ds.ndim:
        raise ValueError(f"{ds.name}: {ds.ndim}-D data but {len(dims)} dims {dims}")
    for axis, dim in enumerate(dims):
        scale = _resolve_scale(ds.parent, dim)
        if scale.shape[0] != ds.shape[axis]:
            raise ValueError(f"{ds.name}: axis {axis} has length {ds.shape[axis]} but "
                             f"dimension {dim!r} has length {scale.shape[0]}")
        ds.dims[axis].attach_scale(scale)


def attach_dims(ds: h5py.Dataset, dims: tuple[str, ...]) -> None:
    """Attach the dimension scales ``dims`` (found in ds's group or above) to ``ds``."""
    _attach_dims(ds, dims)


def _as_storable(name: str, data: Any) -> np.ndarray:
    arr = np.asarray(data)
    if arr.dtype.kind == "b":
        raise TypeError(f"{name}: booleans are not valid netCDF; use write_mask")
    if arr.dtype.kind in "UO":
        return np.asarray(arr, dtype=h5py.string_dtype())
    return arr


def filters(compression: str | None) -> dict:
    """``create_dataset`` keywords for ``compression``: "gzip" is deflate at level 1 after
    HDF5's byte shuffle (both standard filters, readable by netCDF-C, h5py and xarray): on
    the scan's float64 fields 2× faster to write than deflate level 4 alone, and 14 %
    smaller (docs/performance.md)."""
    if compression == "gzip":
        return {"compression": "gzip", "compression_opts": 1, "shuffle": True}
    return {"compression": compression} if compression else {}


def _create(group: h5py.Group, name: str, data: np.ndarray,
            compression: str | None = None) -> h5py.Dataset:
    if name in group:
        raise ValueError(f"{group.name.rstrip('/')}/{name} already exists")
    if (compression == "gzip" and data.dtype.kind in "iuf"
            and data.nbytes >= PARALLEL_DEFLATE_BYTES):
        return _create_deflated(group, name, data)
    return group.create_dataset(name, data=data, **filters(compression))


#: numeric arrays at least this large are deflated chunk by chunk in threads
PARALLEL_DEFLATE_BYTES = 4 << 20


def _create_deflated(group: h5py.Group, name: str, data: np.ndarray) -> h5py.Dataset:
    """The dataset ``create_dataset(name, data=data, **filters("gzip"))`` makes (the same
    chunks, h5py's guess; HDF5's byte shuffle, then deflate at level 1), its chunks
    shuffled and deflated by a thread per core (zlib runs without the GIL) and stored as
    they are (``write_direct_chunk``): the scan's six float64 fields, 58 MB, in 0.57-0.68 s
    on 2 cores instead of HDF5's 0.76-0.82 s (three alternating rounds; the same 30.56 MB)."""
    ds = group.create_dataset(name, shape=data.shape, dtype=data.dtype, **filters("gzip"))
    chunk = ds.chunks
    offsets = list(itertools.product(*(range(0, n, c) for n, c in zip(data.shape, chunk))))

    def deflated(offset: tuple[int, ...]) -> bytes:
        block = np.zeros(chunk, data.dtype)     # an edge chunk is stored whole, zero-filled
        part = data[tuple(slice(o, o + c) for o, c in zip(offset, chunk))]
        block[tuple(slice(0, n) for n in part.shape)] = part
        # HDF5's shuffle: byte k of every element, for k = 0 … itemsize − 1, one after another
        shuffled = block.reshape(-1).view(np.uint8).reshape(-1, data.dtype.itemsize).T
        return zlib.compress(np.ascontiguousarray(shuffled).tobytes(), 1)

    with ThreadPoolExecutor(min(4, usable_cpus())) as pool:
        for offset, payload in zip(offsets, pool.map(deflated, offsets)):
            ds.id.write_direct_chunk(offset, payload)
    return ds


def write_array(group: h5py.Group, name: str, data: Any, *, units: str, long_name: str,
                dims: tuple[str, ...] | None = None, attrs: Mapping[str, Any] | None = None,
                compression: str | None = None) -> h5py.Dataset:
    """Write an array with ``units`` and ``long_name``; ``dims`` names its dimension scales.

    ``units`` is one UDUNITS string ("1" for a number without dimension), never empty.
    """
    _check_units(name, units)
    arr = _as_storable(name, data)
    ds = _create(group, name, arr, compression=compression if arr.ndim else None)
    set_attrs(ds, {"units": units, "long_name": long_name, **(attrs or {})})
    _attach_dims(ds, dims)
    return ds


def _check_units(name: str, units: str) -> None:
    if not isinstance(units, str) or not units.strip():
        raise ValueError(f"{name}: units must be a non-empty UDUNITS string (\"1\" for a "
                         f"dimensionless number), got {units!r}")


def make_dimension(group: h5py.Group, name: str, values: Any, units: str,
                   long_name: str) -> h5py.Dataset:
    """A 1-D coordinate variable that is also an HDF5 dimension scale named ``name``."""
    _check_units(name, units)
    arr = _as_storable(name, values)
    if arr.ndim != 1:
        raise ValueError(f"dimension {name!r} must be 1-D, got shape {arr.shape}")
    ds = _create(group, name, arr)
    ds.make_scale(name)
    set_attrs(ds, {"units": units, "long_name": long_name})
    return ds


def _cf_word(meaning: str) -> str:
    """One CF flag_meanings word: runs of characters other than letters, digits and
    ``_ - . + @`` (blanks, commas, parentheses, ...) become one ``_`` (CF 1.10, sec. 3.5)."""
    return re.sub(r"[^A-Za-z0-9_.+@-]+", "_", meaning.strip()).strip("_")


def write_mask(group: h5py.Group, name: str, data: Any, meanings: Mapping[int, str], *,
               long_name: str | None = None, dims: tuple[str, ...] | None = None,
               compression: str | None = None) -> h5py.Dataset:
    """A boolean mask or a small status code as ``uint8`` with CF flag attributes.

    ``meanings`` maps each code to a word, e.g. ``{0: "diverged", 1: "converged"}``;
    whitespace inside a meaning becomes ``_`` (CF flag_meanings are blank-separated).
    Every value present in ``data`` must have a meaning.
    """
    arr = np.asarray(data)
    if arr.dtype.kind not in "biu" and arr.size:
        raise TypeError(f"{name}: mask must be boolean or integer, got {arr.dtype}")
    codes = sorted(int(k) for k in meanings)
    if not codes or codes[0] < 0 or codes[-1] > 255:
        raise ValueError(f"{name}: flag values must be in 0..255, got {codes}")
    present = set(np.unique(arr.astype(np.int64)).tolist())
    if present - set(codes):
        raise ValueError(f"{name}: values {sorted(present - set(codes))} have no meaning "
                         f"(meanings given for {codes})")
    ds = _create(group, name, arr.astype(np.uint8), compression=compression if arr.ndim else None)
    ds.attrs["long_name"] = long_name or name
    ds.attrs["units"] = "1"
    ds.attrs["flag_values"] = np.asarray(codes, dtype=np.uint8)
    ds.attrs["flag_meanings"] = " ".join(_cf_word(meanings[c]) for c in codes)
    _attach_dims(ds, dims)
    return ds


def flag_meanings(attrs: Mapping[str, Any]) -> dict[int, str]:
    """``{code: meaning}`` from the ``flag_values`` / ``flag_meanings`` attributes."""
    values = np.atleast_1d(np.asarray(attrs["flag_values"])).tolist()
    words = _decode_attr(attrs["flag_meanings"]).split()
    return dict(zip((int(v) for v in values), words))


def write_table(group: h5py.Group, name: str,
                columns: Mapping[str, tuple[Any, str, str]], *,
                attrs: Mapping[str, Any] | None = None) -> h5py.Group:
    """A table as subgroup ``name``: one 1-D dataset per column on a shared ``row`` dimension.

    ``columns`` maps column name to ``(values, units, long_name)``; boolean columns are
    stored as uint8 flags. Column order is kept in the ``columns`` attribute.
    """
    lengths = {col: len(np.atleast_1d(np.asarray(v[0]))) for col, v in columns.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"table {name!r}: columns differ in length: {lengths}")
    n_rows = next(iter(lengths.values()), 0)
    table = group.create_group(name)
    make_dimension(table, "row", np.arange(n_rows, dtype=np.int64), "1", "row index")
    for col, (values, units, long_name) in columns.items():
        arr = np.asarray(values)
        if arr.ndim != 1:
            raise ValueError(f"table {name!r}: column {col!r} must be 1-D, got {arr.shape}")
        if arr.dtype.kind == "b":
            ds = write_mask(table, col, arr, {0: "false", 1: "true"}, long_name=long_name,
                            dims=("row",))
            ds.attrs["units"] = units
        else:
            write_array(table, col, arr, units=units, long_name=long_name, dims=("row",))
    set_attrs(table, {"eqscan_kind": "table", "columns": list(columns), **(attrs or {})})
    return table


# ----------------------------------------------------------------------------- readers

def _decode_attr(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray) and value.dtype.kind in "OS":
        return [_decode_attr(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    return value


def read_attrs(obj: h5py.HLObject) -> dict[str, Any]:
    """The attributes of a group or dataset, decoded (strings as ``str``), scales' own left out."""
    return {k: _decode_attr(obj.attrs[k]) for k in obj.attrs if k not in _SCALE_ATTRS}


def _dim_names(ds: h5py.Dataset) -> tuple[str, ...]:
    return tuple(_scale_name(d[0]) if len(d) else "" for d in ds.dims)


def _scale_name(scale: h5py.Dataset) -> str:
    """The dimension name of a scale: its ``NAME`` (as :func:`make_dimension` sets it),
    else its path's last part. (``scale.name`` alone asks HDF5 to search the file for the
    path, milliseconds per call in a file of many groups.)"""
    name = h5py.h5ds.get_scale_name(scale.id)
    name = name.decode() if isinstance(name, bytes) else (name or "")
    if not name or name.startswith("This is a netCDF dimension"):
        name = scale.name.rsplit("/", 1)[-1]
    return name


def _read_dataset(ds: h5py.Dataset) -> np.ndarray:
    if h5py.check_string_dtype(ds.dtype) is not None:
        return np.asarray(ds.asstr()[()], dtype=object)
    return np.asarray(ds[()])


def check_schema(h5: h5py.Group) -> str:
    """The file's ``eqscan_schema_version``; :class:`SchemaError` if it is newer (major)
    than this eqscan reads. Files from before the attribute existed read as ``"0"``."""
    found = str(_decode_attr(h5.file.attrs.get("eqscan_schema_version", "0")))
    try:
        major = int(found.split(".")[0])
    except ValueError:
        raise SchemaError(f"{h5.file.filename}: eqscan_schema_version = {found!r} is not "
                          f"a version number 'MAJOR.MINOR'") from None
    if major > int(SCHEMA_VERSION.split(".")[0]):
        raise SchemaError(f"{h5.file.filename}: eqscan_schema_version = {found!r}, but this "
                          f"eqscan reads layouts up to {SCHEMA_VERSION}; upgrade eqscan")
    return found


class SchemaError(ValueError):
    """A result file's layout version is not one this eqscan can read."""


@contextlib.contextmanager
def _opened(path_or_group: str | os.PathLike | h5py.Group) -> Iterator[h5py.Group]:
    if isinstance(path_or_group, h5py.Group):
        yield path_or_group
        return
    with h5py.File(path_or_group, "r") as h5:
        check_schema(h5)
        yield h5


def read_group(path_or_group: str | os.PathLike | h5py.Group, name: str = "/", *,
               array_attrs: bool = True) -> dict:
    """Read a group recursively into plain numpy/Python objects.

    Returns ``{"attrs": {...}, "arrays": {name: ndarray}, "array_attrs": {name: {...,
    "dims": (...)}}, "groups": {name: <same structure>}}``. Strings come back as ``str``;
    masks stay uint8 (decode them with :func:`flag_meanings`). ``array_attrs=False``
    leaves the datasets' attributes and dimensions unread (``{}``): a branch's hundreds of
    them took a third of the time of reading it.
    """
    with _opened(path_or_group) as root:
        return _read(root[name], array_attrs)


def _read(group: h5py.Group, array_attrs: bool) -> dict:
    out: dict[str, Any] = {"attrs": read_attrs(group), "arrays": {}, "array_attrs": {},
                           "groups": {}}
    for key, obj in group.items():
        if isinstance(obj, h5py.Group):
            out["groups"][key] = _read(obj, array_attrs)
        else:
            out["arrays"][key] = _read_dataset(obj)
            if array_attrs:
                out["array_attrs"][key] = {**read_attrs(obj), "dims": _dim_names(obj)}
    return out
