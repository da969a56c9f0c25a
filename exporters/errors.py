"""The exporters' error, on its own so that a caller can catch it without importing USD."""


class ExportError(ValueError):
    """A clip, character, audio file or layer_data that cannot be written; the message says which."""
