"""Task plugins; importing this package registers the built-in ones."""
from .base import TASKS, SignalBatch, Task, language_ce, masked_mse, register_task
from . import nico, translation  # noqa: F401  (registration side effect)

__all__ = ["TASKS", "Task", "SignalBatch", "register_task", "language_ce", "masked_mse"]
