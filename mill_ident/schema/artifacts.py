"""HDF5 artifact files (fit.h5, validate.h5): made in memory, writing datasets by path, reading them on demand.

A reader's every failure is a `StageError` naming the file, and the dataset where there is
one: a missing file, a file that is not HDF5, a wrong schema id, a missing dataset.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Mapping

import h5py
import numpy as np

from ..errors import StageError


#: Longest text stored as an HDF5 attribute (an attribute must fit the 64 KiB object header);
#: a longer campaign name is cut there, the whole name stays in params.json.
MAX_ATTRIBUTE_CHARS = 4096


def attribute_text(text: str) -> str:
    """``text`` cut to `MAX_ATTRIBUTE_CHARS` characters for an HDF5 attribute (unchanged when shorter)."""
    return text if len(text) <= MAX_ATTRIBUTE_CHARS else text[:MAX_ATTRIBUTE_CHARS - 1] + "\u2026"


def hdf5_bytes(fill: Any) -> bytes:
    """The bytes of an HDF5 file made in memory by ``fill(buffer)`` (a `io.BytesIO` h5py opens).

    HDF5 is written to memory, and the bytes reach the disk through plain Python I/O, so that
    a full disk is one clean OSError rather than a cascade of HDF5 errors in native code.
    """
    buffer = io.BytesIO()
    fill(buffer)
    return buffer.getvalue()


def write_datasets(path: Path, datasets: Mapping[str, np.ndarray], *, schema: str, campaign: str) -> None:
    """One dataset per entry at the HDF5 path given by its name; root attributes schema and campaign.

    Datasets are written in sorted order without time stamps, so a file is the same bytes for
    the same arrays. Text arrays are stored as variable-length strings, numbers gzip-compressed.
    """
    with h5py.File(path, "w", track_order=True) as f:
        f.attrs["schema"] = schema
        f.attrs["campaign"] = campaign
        for name in sorted(datasets):
            data = np.asarray(datasets[name])
            if data.dtype.kind in "OUS":
                f.create_dataset(name, data=np.asarray(data, dtype=h5py.string_dtype()), track_times=False)
            else:
                f.create_dataset(name, data=data, compression="gzip", compression_opts=4, shuffle=True,
                                 track_times=False)


def _check_size(path: Path, name: str, obj: h5py.Dataset) -> None:
    """A dataset's declared size and chunk count within `mill_ident.limits`, before it is read (issue 15)."""
    from ..limits import MAX_HDF5_CHUNKS, ResourceLimitError, check_declared_bytes

    shape = tuple(int(n) for n in (obj.shape or ()))
    n_values = float(np.prod([float(n) for n in shape])) if shape else 1.0
    try:
        check_declared_bytes(8.0 * n_values, file=str(path), what=f"dataset '{name}' of shape {shape}")
    except ResourceLimitError as exc:
        raise StageError(str(exc)) from None
    if obj.chunks and shape:
        n_chunks = float(np.prod([-(-n // c) for n, c in zip(shape, obj.chunks)]))
        if n_chunks > MAX_HDF5_CHUNKS:
            raise StageError(f"{path}: dataset '{name}' declares {n_chunks:.3g} chunks, more than "
                             f"{MAX_HDF5_CHUNKS:g} (mill_ident.limits.MAX_HDF5_CHUNKS); not read")


def _open(path: Path) -> h5py.File:
    try:
        return h5py.File(path, "r")
    except FileNotFoundError:
        raise StageError(f"{path}: file is missing") from None
    except OSError as exc:
        raise StageError(f"{path}: not a readable HDF5 file: {exc}") from None


def check_schema(path: Path, expected: str) -> str:
    """The campaign name recorded in ``path``; StageError unless its ``schema`` attribute is ``expected``."""
    with _open(path) as h5:
        schema = h5.attrs.get("schema")
        campaign = h5.attrs.get("campaign", "")
    if isinstance(schema, bytes):
        schema = schema.decode()
    if schema != expected:
        raise StageError(f"{path}: schema is {schema!r}, expected {expected!r}")
    return str(campaign.decode() if isinstance(campaign, bytes) else campaign)


def read_all(path: Path, expected_schema: str) -> dict[str, np.ndarray]:
    """Every dataset of an artifact file by its path."""
    check_schema(path, expected_schema)
    out: dict[str, np.ndarray] = {}
    with _open(path) as h5:
        def visit(name: str, obj: Any) -> None:
            if isinstance(obj, h5py.Dataset):
                _check_size(path, name, obj)
                out[name] = obj[()]
        h5.visititems(visit)
    return out


class ArtifactFile:
    """Numeric datasets of one artifact file (or one group of it), read on demand and cached.

    file: the HDF5 file; group: restricts names to one group ("" for the root).
    """

    def __init__(self, file: Path, group: str = "") -> None:
        self.file = Path(file)
        self.group = group.strip("/")
        self._cache: dict[str, np.ndarray] = {}

    def _full(self, name: str) -> str:
        return f"{self.group}/{name}" if self.group else name

    def has(self, name: str) -> bool:
        """True when the dataset exists; StageError when the file itself is missing or unreadable."""
        if name in self._cache:
            return True
        with _open(self.file) as h5:
            return isinstance(h5.get(self._full(name)), h5py.Dataset)

    def get(self, name: str, *, needed_by: str = "") -> np.ndarray:
        """The dataset ``name`` as a float array; StageError naming file and dataset when it is absent."""
        if name in self._cache:
            return self._cache[name]
        why = f" (needed by {needed_by})" if needed_by else ""
        if not self.file.is_file():
            raise StageError(f"{self.file}: file is missing; it should hold dataset '{self._full(name)}'{why}")
        with _open(self.file) as h5:
            obj = h5.get(self._full(name))
            if not isinstance(obj, h5py.Dataset):
                raise StageError(f"{self.file}: dataset '{self._full(name)}' is missing{why}")
            _check_size(self.file, self._full(name), obj)
            try:
                value = np.asarray(obj[()], dtype=float)
            except (TypeError, ValueError) as exc:
                raise StageError(f"{self.file}: dataset '{self._full(name)}' is not numeric: {exc}") from None
        self._cache[name] = value
        return value

    def groups(self) -> set[str]:
        """Every group path in the file."""
        out: set[str] = set()
        with _open(self.file) as h5:
            h5.visititems(lambda n, obj: out.add(n) if isinstance(obj, h5py.Group) else None)
        return out
