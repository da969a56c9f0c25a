"""Exporters of simulated dances.

`from exporters import Clip, write_clip` (USD). The validator is `from exporters.validate
import validate`: a package attribute of the same name as its module would be replaced
by the module whenever the module is imported, so it is not re-exported here.
"""

from exporters.errors import ExportError

__all__ = ["Clip", "ExportError", "write_clip", "read_layer_data"]
_USD = {"Clip", "write_clip", "read_layer_data"}  # imported from exporters.usd (and so USD) on first use


def __getattr__(name: str):
    if name in _USD:
        from exporters import usd

        return getattr(usd, name)
    raise AttributeError(f"module 'exporters' has no attribute {name!r}")
