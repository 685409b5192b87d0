"""Writing a fit: ``params.json`` (campaign-format.md schema plus diagnostics) and ``fit.h5`` artifacts."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from ..atomic import atomic_path, write_json_atomic
from .pipeline import FitResult

PARAMS_FILE = "params.json"
ARTIFACTS_FILE = "fit.h5"


def write_fit(result: FitResult, out_dir: str | Path) -> dict[str, Path]:
    """Write ``fit.h5`` then ``params.json`` into ``out_dir``, each atomically.

    params.json goes last: its presence means the fit is complete.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    h5_path = out / ARTIFACTS_FILE
    with atomic_path(h5_path) as tmp:
        write_artifacts(tmp, result.artifacts())
    json_path = out / PARAMS_FILE
    write_json_atomic(json_path, result.params.to_dict())
    return {"params": json_path, "artifacts": h5_path}


def write_artifacts(path: str | Path, artifacts: dict[str, np.ndarray]) -> None:
    """One dataset per artifact, at the HDF5 path given by its name (``stage/.../name``)."""
    with h5py.File(path, "w", track_order=True) as f:
        for name in sorted(artifacts):
            data = np.asarray(artifacts[name])
            if data.dtype.kind in "OUS":
                data = np.asarray(data, dtype=h5py.string_dtype())
                f.create_dataset(name, data=data, track_times=False)
            else:
                f.create_dataset(name, data=data, compression="gzip", compression_opts=4, shuffle=True,
                                 track_times=False)


def read_artifacts(path: str | Path) -> dict[str, np.ndarray]:
    """Every dataset of a fit.h5 by its path."""
    out: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
        f.visititems(visit)
    return out
