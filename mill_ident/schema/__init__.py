"""The owner of every output file: names, schema ids, typed documents and their readers and writers.

- `names`: schema ids, file names, every HDF5 dataset name.
- `fit`: params.json + fit.h5 (`FitDocument`, `write_fit`, `read_fit`, `read_fit_artifacts`).
- `results`: params.json ``results``, the numbers the report and the CLI show (`FitResults`).
- `validation`: validate.json + validate.h5 (`ValidationDocument`, `write_validation`, `read_validation`).

The stages write through these, the report and batch read through them; a read error is a
`MillIdentError` naming the file and the key. Names are imported on first use (PEP 562), so
that `mill_ident.model.params` can use `names` without importing the documents.
"""

from importlib import import_module

#: public name -> module that defines it
_SOURCES = {
    "FitDocument": "fit", "FitProvenance": "fit", "StageRecord": "fit", "ParameterValue": "fit",
    "write_fit": "fit", "read_fit": "fit", "read_fit_artifacts": "fit", "open_fit_artifacts": "fit",
    "fit_artifacts": "fit", "FitResults": "results",
    "ValidationDocument": "validation", "ValidatedRun": "validation", "SkippedRun": "validation",
    "write_validation": "validation", "read_validation": "validation", "validation_document": "validation",
    "ArtifactFile": "artifacts",
}

__all__ = ["names", *_SOURCES]


def __getattr__(name: str):
    """Import a public name from its module on first use."""
    if name == "names":
        return import_module(f"{__name__}.names")
    if name not in _SOURCES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f"{__name__}.{_SOURCES[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The public names, for tab completion."""
    return sorted(__all__)
