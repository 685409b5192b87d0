"""Writing a fit: moved to `mill_ident.schema.fit` (the owner of params.json and fit.h5).

Kept as a re-export for code that still imports it from here; new code imports from
`mill_ident.schema`.
"""

from ..schema.fit import read_fit_artifacts as read_artifacts, write_fit  # noqa: F401

__all__ = ["write_fit", "read_artifacts"]
