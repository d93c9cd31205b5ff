"""Exceptions that carry a user-facing message (the CLI prints them without a traceback)."""


class CrossLLMError(Exception):
    """Base class: the message names what is wrong and what is valid."""


class ConfigError(CrossLLMError, ValueError):
    pass


class ModelLoadError(CrossLLMError, OSError):
    pass


class CheckpointError(CrossLLMError, ValueError):
    pass
