"""Exporters of simulated dances.

`from exporters import Clip, write_clip` (USD). The validator is `from exporters.validate
import validate`: a package attribute of the same name as its module would be replaced
by the module whenever the module is imported, so it is not re-exported here.
Names resolve on first use, so importing the package does not load USD.
"""

_EXPORTS = {
    "Clip": "exporters.usd",
    "ExportError": "exporters.usd",
    "write_clip": "exporters.usd",
    "read_layer_data": "exporters.usd",
}

__all__ = list(_EXPORTS)


def __getattr__(name):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'exporters' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(_EXPORTS[name]), name)
