"""Moved to :mod:`aiml.analysis.evaluate`; this path stays for plugins written against 0.1."""

from aiml.analysis.evaluate import (
    MAX_TARGETS,
    load_targets,
    reach,
    split_text,
    summarise,
    task_parameters,
)

__all__ = [
    "MAX_TARGETS",
    "load_targets",
    "reach",
    "split_text",
    "summarise",
    "task_parameters",
]
