"""Exporters of simulated dances.

`from exporters import Clip, write_clip` (USD). The validator is `from exporters.validate
import validate`: a package attribute of the same name as its module would be replaced
by the module whenever the module is imported, so it is not re-exported here.
"""

from exporters.usd import Clip, ExportError, read_layer_data, write_clip

__all__ = ["Clip", "ExportError", "write_clip", "read_layer_data"]
