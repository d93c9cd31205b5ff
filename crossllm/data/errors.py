"""Errors raised by the data layer."""

from __future__ import annotations

from ..errors import CrossLLMError


class DataError(CrossLLMError, ValueError):
    """A data set is missing, malformed or cannot be obtained.

    A ValueError, so callers that only know built-in exceptions still catch
    it, and a CrossLLMError, so the CLI prints it without a traceback. The
    message always names the offending path (file, line) or lists what was
    tried, so the user can fix it without reading the code.
    """
